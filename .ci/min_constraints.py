"""The declared minimum versions of pyproject.toml, as pip constraints, and a check of them.

`make test-min` (run by `.ci/run`) installs the package with these constraints in a venv of its
own and runs the suite there, so a floor that is too low fails CI.

    python .ci/min_constraints.py [EXTRA ...] > constraints.txt   every floor, pinned (==)
    python .ci/min_constraints.py --check [EXTRA ...]             exit 1 unless each installed
                                                                  version is its floor

Requirements whose marker does not apply to this Python are left out, and so are those without a
floor (there are none: tests/test_packaging.py checks that every dependency has one).
"""

from __future__ import annotations

import importlib.metadata
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent


def floors(extras: list[str]) -> dict[str, str]:
    """Distribution name -> declared floor, for the dependencies and the given extras."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in extras:
        reqs += project["optional-dependencies"][extra]
    out: dict[str, str] = {}
    for line in reqs:
        req = Requirement(line)
        if req.marker is not None and not req.marker.evaluate():
            continue
        for spec in req.specifier:
            if spec.operator in (">=", "=="):
                out[req.name] = spec.version
    return out


def _release(version: str) -> tuple[int, ...]:
    release = Version(version).release  # local labels (torch's "+cpu") do not count
    return release + (0,) * (4 - len(release))


def check(extras: list[str]) -> list[str]:
    """One line per dependency whose installed version is not its floor."""
    wrong = []
    for name, floor in sorted(floors(extras).items()):
        installed = importlib.metadata.version(name)
        if _release(installed) != _release(floor):
            wrong.append(f"{name}: installed {installed}, declared floor {floor}")
    return wrong


if __name__ == "__main__":
    args = sys.argv[1:]
    if args[:1] == ["--check"]:
        problems = check(args[1:] or ["dev"])
        for line in problems:
            print(f"not at its floor: {line}", file=sys.stderr)
        print(f"{len(floors(args[1:] or ['dev'])) - len(problems)} dependencies at their floor")
        sys.exit(1 if problems else 0)
    for name, version in sorted(floors(args).items()):
        print(f"{name}=={version}")
