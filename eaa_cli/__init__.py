"""eaa: Explainable Action Advising (Guo et al., ICRA 2023) as a command-line toolkit and API.

What a notebook needs is importable from here; heavy modules (torch, sklearn) load on first use::

    import eaa_cli
    store = eaa_cli.ArtifactStore("artifacts")
    teacher = eaa_cli.train_teacher(eaa_cli.TrainTeacherConfig(env="usar-4room-norubble"), store)
    tree = eaa_cli.distill(eaa_cli.DistillConfig(), teacher.id, store)
    run = eaa_cli.advise(eaa_cli.AdviseConfig(episodes=500), teacher.id, tree.id, store)

The stages (``train_teacher``, ``import_teacher``, ``distill``, ``advise``, ``transfer``,
``train_ltt``, ``plot_figure``) each take a config and input ids and return the new artefact's
manifest;
``load_pipeline``, ``plan`` and ``run_plan`` plan and build a figure's cells as ``eaa sweep`` does.
"""

from __future__ import annotations

import importlib
from typing import Any

from eaa_cli.numerics import pin_cpu_kernels

pin_cpu_kernels()  # before numpy and torch load: the same kernels on every x86-64 CPU

__version__ = "0.1.0"

_EXPORTS = {
    "make": "eaa_cli.envs",
    "list_envs": "eaa_cli.envs",
    "ArtifactStore": "eaa_cli.store",
    "read_events": "eaa_cli.events",
    "summarize": "eaa_cli.events",
    "TrainTeacherConfig": "eaa_cli.stages.train_teacher",
    "train_teacher": "eaa_cli.stages.train_teacher",
    "DistillConfig": "eaa_cli.stages.distill",
    "distill": "eaa_cli.stages.distill",
    "load_tree": "eaa_cli.stages.distill",
    "load_teacher": "eaa_cli.stages.teachers",
    "ImportTeacherConfig": "eaa_cli.stages.import_teacher",
    "import_teacher": "eaa_cli.stages.import_teacher",
    "evaluate_artifact": "eaa_cli.stages.evaluate",
    "AdviseConfig": "eaa_cli.stages.advise",
    "advise": "eaa_cli.stages.advise",
    "load_run": "eaa_cli.stages.advise",
    "TransferConfig": "eaa_cli.stages.transfer",
    "transfer": "eaa_cli.stages.transfer",
    "LttConfig": "eaa_cli.stages.train_ltt",
    "train_ltt": "eaa_cli.stages.train_ltt",
    "plot_curves": "eaa_cli.stages.plot",
    "plot_figure": "eaa_cli.stages.figures",
    "load_pipeline": "eaa_cli.pipelines",
    "plan": "eaa_cli.pipelines",
    "run_plan": "eaa_cli.sweep",
    "defaults_for": "eaa_cli.defaults",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'eaa_cli' has no attribute {name!r}")
