"""The compiled HFO simulator core: building it with mypyc, and choosing it or the source.

``make install`` (or ``python -m eaa_cli.envs.hfo_native build`` after ``pip install
"eaa[native]"``) compiles ``eaa_cli/envs/hfo_sim.py`` with mypyc into the extension module
``eaa_cli.envs._hfo_sim_native``, next to the source. It needs a C compiler; without one the
build says so and the source runs. The two compute the same trajectories bit for bit
(``tests/test_hfo_native.py`` replays seeded trials through both); the compiled one runs about
1.8-2.7x as many cycles per second (``benchmarks/bench_hfo.py``).

The build records the sha256 of the source it was compiled from. A build that no longer matches
``hfo_sim.py`` (the source was edited since) is never used: the source runs, with a warning that
names the fix. ``EAA_HFO_SIM`` chooses:

- ``auto`` (default): the compiled core when it is built and current, else the source;
- ``python``: always the source (debugging, profiling with cProfile);
- ``compiled``: the compiled core, or a one-line error saying why it cannot be used.

``python -m eaa_cli.envs.hfo_native`` prints which core runs; ``... build`` (re)compiles it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from eaa_cli.envs import hfo_sim
from eaa_cli.errors import ConfigError, DependencyMissingError

__all__ = ["NATIVE_MODULE", "SimCore", "source_sha256", "select_sim_core", "build_native"]

NATIVE_MODULE = "eaa_cli.envs._hfo_sim_native"
"""Import name of the compiled build (``setup.py`` writes it; absent on a pure install)."""

_MODES = ("auto", "python", "compiled")
_REBUILD = "rebuild it with `make install` (or `python -m eaa_cli.envs.hfo_native build`)"


@dataclass(frozen=True)
class SimCore:
    """The simulator class that runs and why.

    Attributes
    ----------
    kind : "compiled" (the mypyc build) or "python" (``hfo_sim.py`` itself)
    sim_class : the ``HfoSim`` class to instantiate
    reason : one line for people (shown by ``eaa envs list`` and the benchmark)
    """

    kind: Literal["compiled", "python"]
    sim_class: type[hfo_sim.HfoSim]
    reason: str


@functools.cache
def source_sha256() -> str:
    """sha256 of ``hfo_sim.py`` as first read by this process (what a current build records).

    Read once: every env built afterwards compares against the same source, the one imported.
    """
    return hashlib.sha256(Path(hfo_sim.__file__).read_bytes()).hexdigest()


def select_sim_core(mode: str | None = None) -> SimCore:
    """The simulator core for ``mode`` (default: the ``EAA_HFO_SIM`` variable, else "auto").

    Raises
    ------
    ConfigError : ``mode`` is not auto / python / compiled
    DependencyMissingError : ``mode="compiled"`` but the build is missing or out of date
    """
    mode = os.environ.get("EAA_HFO_SIM", "auto") if mode is None else mode
    if mode not in _MODES:
        raise ConfigError(
            f"EAA_HFO_SIM={mode!r} is not one of {', '.join(_MODES)}; unset it or pick one."
        )
    if mode == "python":
        return SimCore("python", hfo_sim.HfoSim, "pure Python (hfo_sim.py; EAA_HFO_SIM=python)")
    try:
        native = importlib.import_module(NATIVE_MODULE)
    except ImportError as exc:
        if mode == "compiled":
            raise DependencyMissingError(
                f"EAA_HFO_SIM=compiled but the compiled HFO simulator is not installed ({exc}); "
                f"{_REBUILD} with a C compiler, or unset EAA_HFO_SIM."
            ) from None
        return SimCore(
            "python", hfo_sim.HfoSim, "pure Python (hfo_sim.py; no compiled build installed)"
        )
    built_from = getattr(native, "SOURCE_SHA256", None)
    if built_from != source_sha256():
        message = (
            f"the compiled HFO simulator ({Path(native.__file__).name}) was built from another "
            f"version of hfo_sim.py; {_REBUILD}"
        )
        if mode == "compiled":
            raise DependencyMissingError(
                f"EAA_HFO_SIM=compiled but {message}, or unset EAA_HFO_SIM."
            )
        warnings.warn(f"{message}; running the pure-Python source meanwhile.", stacklevel=2)
        return SimCore(
            "python", hfo_sim.HfoSim, "pure Python (hfo_sim.py; the compiled build is stale)"
        )
    return SimCore("compiled", native.HfoSim, "compiled (mypyc build of hfo_sim.py)")


# ----------------------------------------------------------------------------------------------
# building
# ----------------------------------------------------------------------------------------------

# Run by a child Python in a scratch directory holding eaa_cli/envs/_hfo_sim_native.py: mypyc
# type-checks and translates it to C, setuptools compiles that in place. Contraction of a * b + c
# into one fused instruction is switched off so that compiled arithmetic rounds as CPython's does.
_SETUP_SCRIPT = """
import sys
from mypyc.build import mypycify
from setuptools import setup

extensions = mypycify(["--ignore-missing-imports", "eaa_cli/envs/{name}.py"], opt_level="3")
for ext in extensions:
    if sys.platform != "win32":
        ext.extra_compile_args = [*ext.extra_compile_args, "-ffp-contract=off"]
setup(name="eaa-hfo-native", ext_modules=extensions, script_args=["build_ext", "--inplace"])
"""


def build_native(target: Path | None = None, *, verbose: bool = False) -> list[Path]:
    """Compile ``hfo_sim.py`` into ``_hfo_sim_native`` in ``target`` (default: next to it).

    The source is copied, stamped with its sha256 (``SOURCE_SHA256``) and compiled in a scratch
    directory; only a complete build is moved into ``target`` (existing files are replaced
    atomically). Returns the installed files.

    Raises
    ------
    DependencyMissingError : mypyc is not installed, or the C compilation failed
    """
    try:
        import mypyc  # noqa: F401
    except ImportError:
        raise DependencyMissingError(
            'mypyc is not installed; pip install "eaa[native]" (or run `make install`).'
        ) from None
    source = Path(hfo_sim.__file__)
    target = source.parent if target is None else Path(target)
    name = NATIVE_MODULE.rsplit(".", 1)[1]
    text = source.read_bytes()
    stamp = f'\nSOURCE_SHA256 = "{hashlib.sha256(text).hexdigest()}"\n'.encode()
    with tempfile.TemporaryDirectory(prefix="eaa-hfo-native-") as tmp:
        package = Path(tmp, "eaa_cli", "envs")
        package.mkdir(parents=True)
        Path(tmp, "eaa_cli", "__init__.py").write_text("")
        (package / "__init__.py").write_text("")
        (package / f"{name}.py").write_bytes(text + stamp)
        Path(tmp, "setup_native.py").write_text(_SETUP_SCRIPT.format(name=name))
        done = subprocess.run(
            [sys.executable, "setup_native.py"],
            cwd=tmp,
            capture_output=not verbose,
            text=True,
            check=False,
        )
        suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
        built = sorted(package.glob(f"{name}*{suffix}"))
        if done.returncode != 0 or not built:
            tail = (done.stderr or done.stdout or "").strip().splitlines()[-1:]
            raise DependencyMissingError(
                f"compiling {source.name} with mypyc failed ({tail[0] if tail else 'no output'}); "
                "is a C compiler installed? The pure-Python source keeps running."
            )
        installed = []
        # the shared runtime (name__mypyc) before the module that loads it
        for path in sorted(built, key=lambda p: "__mypyc" not in p.name):
            dest = target / path.name
            partial = target / f".{path.name}.partial"
            shutil.copyfile(path, partial)
            os.replace(partial, dest)
            installed.append(dest)
    return installed


def main(argv: list[str] | None = None) -> int:
    """``python -m eaa_cli.envs.hfo_native [build [--verbose] [--optional]]``."""
    args = sys.argv[1:] if argv is None else argv
    usage = "usage: python -m eaa_cli.envs.hfo_native [build [--verbose] [--optional]]"
    unknown = sorted(set(args[1:]) - {"--verbose", "--optional"})
    if args[:1] == ["build"] and unknown:
        print(f"error: unknown option(s) {' '.join(unknown)}; {usage}", file=sys.stderr)
        return 2
    if args[:1] == ["build"]:
        try:
            for path in build_native(verbose="--verbose" in args):
                print(f"built {path}")
        except DependencyMissingError as exc:
            print(f"{'note' if '--optional' in args else 'error'}: {exc}", file=sys.stderr)
            return 0 if "--optional" in args else 1
    elif args:
        print(f"error: unknown command {args[0]!r}; {usage}", file=sys.stderr)
        return 2
    try:
        core = select_sim_core()
    except (ConfigError, DependencyMissingError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"HFO simulator core: {core.reason}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
