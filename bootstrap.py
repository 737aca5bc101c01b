"""Set up uavswarm in ``.venv`` (when it is missing or stale) and run the main job or the tests.

    python3 bootstrap.py reproduce   # the main job: paper_adapt, quick preset, into runs/quick
    python3 bootstrap.py test        # lint (ruff) and the whole test suite
    python3 bootstrap.py install     # only the set-up

The main job, ``uavswarm reproduce paper_adapt --preset quick``, trains meta-DRL and the
paper's baselines on a small task distribution and ends with Table II and its reading in one
line; ``uavswarm reproduce paper --preset quick`` runs the paper's own settings, under which
every method learns the same policy (docs/reproduction.md).

Needs nothing but Python ≥ 3.10.  The steps, for people who keep their own environment:

    python3 -m venv .venv && . .venv/bin/activate
    pip install torch==2.13.0            # CPU torch first (see TORCH below)
    pip install -e ".[dev,ray,examples]" # the package, its test tools, Ray and the RL clients
    python -m scenarios.warmup           # compile the numba kernels once (optional)
    uavswarm reproduce paper_adapt --preset quick --out runs/quick
    ruff check . && python -m pytest -p no:cacheprovider

``TORCH`` (environment variable) is what ``pip install`` is given for torch before the package
(default ``torch==2.13.0``, the CPU wheel on the project's machines; elsewhere e.g.
``TORCH="torch --index-url https://download.pytorch.org/whl/cpu"``); the package itself asks only
for ``torch>=2.3``.  The install is redone when ``pyproject.toml`` or the extras change (a stamp
file in ``.venv`` records what was installed).  After an install, and whenever the kernels'
source changed since the last one, ``python -m scenarios.warmup`` compiles the numba kernels
into their cache (``scenarios.warmup``), so that the first run does not pay that compilation.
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
MAIN_JOB = ("reproduce", "paper_adapt", "--preset", "quick", "--out", "runs/quick")
"""``uavswarm``'s arguments for the main job: the quick reproduction whose Table II shows
meta-DRL's advantage (``paper``'s own settings collapse every method onto one policy)."""
KERNELS = ("uavswarm/_kernels.py", "agents/_kernels.py")
"""The numba kernels' sources: numba's cache is keyed by their content, so the warm-up is
redone when they change."""


def run(*cmd: str | Path) -> None:
    print("+", " ".join(shlex.quote(str(c)) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], cwd=ROOT, check=True)


def project_key() -> str:
    """What an install depends on besides the extras: the project file and the torch spec."""
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    return f"{digest} {os.environ.get('TORCH', 'torch==2.13.0')}"


def kernels_key() -> str:
    """What the compiled kernels' cache depends on: their sources."""
    digest = hashlib.sha256()
    for name in KERNELS:
        digest.update((ROOT / name).read_bytes())
    return digest.hexdigest()


def read_stamp() -> dict:
    """The install's stamp (``{}`` when there is none)."""
    return json.loads(STAMP.read_text()) if STAMP.is_file() else {}


def installed_extras() -> set[str] | None:
    """The extras installed for the current project key, or None when there is no such install."""
    stamp = read_stamp()
    return set(stamp["extras"]) if stamp.get("key") == project_key() else None


def install(extras: str) -> None:
    """Create ``.venv`` if it is missing and install the project with ``extras``, unless the
    same project file was installed with those extras (or more) already; then compile the
    kernels (``scenarios.warmup``) unless they were compiled from the same sources since."""
    if not PY.exists():
        print(f"creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    want = {e for e in extras.split(",") if e}
    have = installed_extras()
    if have is None or not want <= have:
        want |= have or set()
        run(PY, "-m", "pip", "install", "-q", "--upgrade", "pip")
        run(PY, "-m", "pip", "install", "-q",
            *shlex.split(os.environ.get("TORCH", "torch==2.13.0")))
        run(PY, "-m", "pip", "install", "-q", "-e",
            f".[{','.join(sorted(want))}]" if want else ".")
        STAMP.write_text(json.dumps({"key": project_key(), "extras": sorted(want)}) + "\n")
    stamp = read_stamp()
    if stamp.get("kernels") != kernels_key():
        run(PY, "-m", "scenarios.warmup")
        STAMP.write_text(json.dumps({**stamp, "kernels": kernels_key()}) + "\n")


def main(argv: list[str]) -> int:
    if len(argv) != 1 or argv[0] not in EXTRAS:
        print("\n\n".join(__doc__.split("\n\n")[:3]), file=sys.stderr)  # the commands
        print(f"usage: python3 bootstrap.py {{{','.join(EXTRAS)}}}", file=sys.stderr)
        return 2
    cmd = argv[0]
    try:
        install(EXTRAS[cmd])
        if cmd == "reproduce":
            run(BIN / "uavswarm", *MAIN_JOB)
        elif cmd == "test":
            run(BIN / "ruff", "check", ".")
            run(PY, "-m", "pytest", "-p", "no:cacheprovider")
    except subprocess.CalledProcessError as e:
        return e.returncode or 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
