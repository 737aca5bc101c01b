"""The application: the scenario files (package data beside these modules) and the ``uavswarm``
command, one module per subcommand (docs/architecture.md)."""
