"""Which HFO simulator core runs: the mypyc-compiled build of ``hfo_sim.py`` or its source.

``pip install`` (and so ``make install``) compiles ``eaa_cli/envs/hfo_sim.py`` with mypyc into
the extension module ``eaa_cli.envs._hfo_sim_native`` when a C compiler is at hand (``setup.py``;
without one the install goes on and the source runs). The two compute the same trajectories bit
for bit (``tests/test_hfo_native.py`` replays seeded trials through both); the compiled one runs
about 1.6-1.8x as many cycles per second (``benchmarks/bench_hfo.py --sim``).

The build records the sha256 of the source it was compiled from. A build that no longer matches
``hfo_sim.py`` (the source was edited after an editable install) is never used: the source runs,
with a warning that names the fix. ``EAA_HFO_SIM`` chooses:

- ``auto`` (default): the compiled core when it is built and current, else the source;
- ``python``: always the source (debugging, profiling with cProfile);
- ``compiled``: the compiled core, or a one-line error saying why it cannot be used.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from eaa_cli.envs import hfo_sim
from eaa_cli.errors import ConfigError, DependencyMissingError

__all__ = ["NATIVE_MODULE", "SimCore", "source_sha256", "select_sim_core"]

NATIVE_MODULE = "eaa_cli.envs._hfo_sim_native"
"""Import name of the compiled build (``setup.py`` writes it; absent on a pure install)."""

_MODES = ("auto", "python", "compiled")
_REBUILD = "rebuild it with `make install` (or `pip install -e .`)"


@dataclass(frozen=True)
class SimCore:
    """The simulator class that runs and why.

    Attributes
    ----------
    kind : "compiled" (the mypyc build) or "python" (``hfo_sim.py`` itself)
    sim_class : the ``HfoSim`` class to instantiate
    reason : one line for people (shown by ``eaa envs info hfo-2v2`` and the benchmark)
    """

    kind: Literal["compiled", "python"]
    sim_class: type[hfo_sim.HfoSim]
    reason: str


def source_sha256() -> str:
    """sha256 of ``hfo_sim.py`` as it is on disk (what a current build must record)."""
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
