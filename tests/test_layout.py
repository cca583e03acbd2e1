"""Moving code between modules changes no number: a tiny fixed-seed pipeline gives recorded curves.

The expected values below were recorded from the code as it was before ``cli.py`` and
``sweep.py`` were split into smaller modules and the advised-student loop of ``stages/advise.py``
became public. A restructuring that changes any of them changed behaviour,
not just layout.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from eaa_cli.stages.advise import ADVISED_COMA, AdviseConfig, advise
from eaa_cli.stages.distill import DistillConfig, distill
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.stages.transfer import TransferConfig, transfer
from eaa_cli.store import ArtifactStore

# --- recorded before the module move (do not edit to make a failing test pass) -----------------
TEACHER_ID = "a21c560185c1"
TEACHER_CURVE = [(0, 1.0, 3.0), (400, 1.0, 3.0), (800, 3.0, 4.58257569495584)]
TREE_ID = "80b4430b5fa5"
RUN_ID = "d9b0c88ce75f"
RUN_RETURNS = [10.0 if i in (2, 12, 18, 23, 27, 30, 32, 38) else 0.0 for i in range(40)]
RUN_OWN_ADVANTAGE = [0.0012544678974275789, 0.0033957906623664717]
TRANSFER_ID = "f41335cfbbcc"
TRANSFER_RETURNS = [10.0 if i == 25 else 0.0 for i in range(30)]
TRANSFER_REUSE = [28, 30, 30, 30, 29] + [30] * 25
TRANSFER_REUSE_ADVANTAGE = [0.02389723860389934, 0.03498816588169171]
# the advise default's student of the recording (advice replay became the default later)
NO_REPLAY = dataclasses.replace(ADVISED_COMA, advice_replay=0)
# the advantages are float32 values averaged over a window: tolerance from their dtype
REL = 100 * float(np.finfo(np.float32).eps)


def _curves(store: ArtifactStore, manifest) -> dict:
    return json.loads(store.file(manifest, "curves.json").read_text())


def test_a_tiny_pipeline_gives_the_curves_recorded_before_the_move(tmp_path) -> None:
    store = ArtifactStore(tmp_path)
    teacher = train_teacher(
        TrainTeacherConfig(episodes=800, eval_every=400, eval_episodes=10, seed=1), store
    )
    curve = json.loads(store.file(teacher, "curve.json").read_text())
    assert teacher.id == TEACHER_ID
    assert [(p["episode"], p["mean_return"], p["std_return"]) for p in curve] == TEACHER_CURVE

    tree = distill(
        DistillConfig(
            iterations=1,
            samples=500,
            teacher_episodes=10,
            rollouts=5,
            heldout_episodes=5,
            eval_episodes=5,
        ),
        teacher.id,
        store,
    )
    assert tree.id == TREE_ID
    assert (tree.metrics["n_rows"], tree.metrics["nodes_medic"]) == (225, 3)

    run = advise(
        AdviseConfig(
            episodes=40,
            eval_every=20,
            eval_episodes=5,
            heuristic="early",
            method="aa",
            budget=300,
            seed=1,
            coma=NO_REPLAY,  # the advise default when these numbers were recorded
        ),
        teacher.id,
        tree.id,
        store,
    )
    curves = _curves(store, run)
    assert run.id == RUN_ID
    assert curves["training"]["return"] == RUN_RETURNS
    assert curves["training"]["n_advice"] == [30] * 10 + [0] * 30
    own = [p["learning"]["own"]["advantage"] for p in curves["points"][1:]]
    assert own == pytest.approx(RUN_OWN_ADVANTAGE, rel=REL)

    moved = transfer(
        TransferConfig(
            target_env="usar-4room-rubble3",
            method="eaa",
            heuristic="early",
            episodes=30,
            eval_every=15,
            eval_episodes=3,
            budget=200,
            seed=1,
        ),
        store,
        teacher=teacher.id,
        tree=tree.id,
    )
    curves = _curves(store, moved)
    assert moved.id == TRANSFER_ID
    assert curves["training"]["return"] == TRANSFER_RETURNS
    assert curves["training"]["n_reuse"] == TRANSFER_REUSE
    reuse = [p["learning"]["reuse"]["advantage"] for p in curves["points"][1:]]
    assert reuse == pytest.approx(TRANSFER_REUSE_ADVANTAGE, rel=REL)
