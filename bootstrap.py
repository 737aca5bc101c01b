"""Set up uavswarm in ``.venv`` (when it is missing or stale) and run the main job or the tests.

    python3 bootstrap.py reproduce   # the main job: scenario paper, quick preset, into runs/quick
    python3 bootstrap.py test        # lint (ruff) and the whole test suite
    python3 bootstrap.py install     # only the set-up

Needs nothing but Python ≥ 3.10.  The steps, for people who keep their own environment:

    python3 -m venv .venv && . .venv/bin/activate
    pip install torch==2.13.0            # CPU torch first (see TORCH below)
    pip install -e ".[dev,ray,examples]" # the package, its test tools, Ray and the RL clients
    uavswarm reproduce paper --preset quick --out runs/quick
    ruff check . && python -m pytest -p no:cacheprovider

``TORCH`` (environment variable) is what ``pip install`` is given for torch before the package
(default ``torch==2.13.0``, the CPU wheel on the project's machines; elsewhere e.g.
``TORCH="torch --index-url https://download.pytorch.org/whl/cpu"``); the package itself asks only
for ``torch>=2.3``.  The install is redone when ``pyproject.toml`` or the extras change (a stamp
file in ``.venv`` records what was installed).
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".uavswarm-install"
EXTRAS = {"reproduce": "", "install": "dev,ray,examples", "test": "dev,ray,examples"}
"""The extras each command installs: the main job needs none; the tests need the test tools and
Ray (``uavswarm sweep``'s tests)."""


def run(*cmd: str | Path) -> None:
    print("+", " ".join(shlex.quote(str(c)) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], cwd=ROOT, check=True)


def project_key() -> str:
    """What an install depends on besides the extras: the project file and the torch spec."""
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    return f"{digest} {os.environ.get('TORCH', 'torch==2.13.0')}"


def installed_extras() -> set[str] | None:
    """The extras installed for the current project key, or None when there is no such install."""
    if not STAMP.is_file():
        return None
    stamp = json.loads(STAMP.read_text())
    return set(stamp["extras"]) if stamp.get("key") == project_key() else None


def install(extras: str) -> None:
    """Create ``.venv`` if it is missing and install the project with ``extras``, unless the
    same project file was installed with those extras (or more) already."""
    if not PY.exists():
        print(f"creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    want = {e for e in extras.split(",") if e}
    have = installed_extras()
    if have is not None and want <= have:
        return
    want |= have or set()
    run(PY, "-m", "pip", "install", "-q", "--upgrade", "pip")
    run(PY, "-m", "pip", "install", "-q", *shlex.split(os.environ.get("TORCH", "torch==2.13.0")))
    run(PY, "-m", "pip", "install", "-q", "-e", f".[{','.join(sorted(want))}]" if want else ".")
    STAMP.write_text(json.dumps({"key": project_key(), "extras": sorted(want)}) + "\n")


def main(argv: list[str]) -> int:
    if len(argv) != 1 or argv[0] not in EXTRAS:
        print(__doc__.split("\n\n")[0], file=sys.stderr)
        print(f"usage: python3 bootstrap.py {{{','.join(EXTRAS)}}}", file=sys.stderr)
        return 2
    cmd = argv[0]
    install(EXTRAS[cmd])
    try:
        if cmd == "reproduce":
            run(BIN / "uavswarm", "reproduce", "paper", "--preset", "quick", "--out",
                "runs/quick")
        elif cmd == "test":
            run(BIN / "ruff", "check", ".")
            run(PY, "-m", "pytest", "-p", "no:cacheprovider")
    except subprocess.CalledProcessError as e:
        return e.returncode or 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
