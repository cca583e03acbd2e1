"""Advice must make the student's own network learn (docs/learning-from-advice.md).

With the original COMA update an advised student learns *against* the advice: the critic
over-rates the overridden action, the counterfactual advantage of the advised one is mostly
negative, and the network ends below an unadvised student. These runs use the authors' no-rubble
teacher (``../shared/reference``; skipped without it) on ``usar-4room-norubble``, 3,000 episodes,
mistake correcting — the check of the docs, evaluated at fewer points (evaluation does not touch
training, so the final returns are those of the full check).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from eaa_cli.learners.coma import ComaConfig
from eaa_cli.stages.advise import ADVISED_COMA, AdviseConfig, advise
from eaa_cli.stages.import_legacy import ImportLegacyConfig, import_legacy_teacher
from eaa_cli.store import ArtifactStore

LEGACY = (
    Path(__file__).resolve().parents[2]
    / "shared"
    / "reference"
    / "usar_legacy_teachers"
    / "Simple_4_Room"
    / "no_rubble"
)

pytestmark = pytest.mark.skipif(not LEGACY.exists(), reason="../shared/reference is absent")

CHECK = {"episodes": 3000, "eval_every": 1000, "eval_episodes": 20, "seed": 0}


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> ArtifactStore:
    st = ArtifactStore(tmp_path_factory.mktemp("store"))
    import_legacy_teacher(ImportLegacyConfig(path=LEGACY, eval_episodes=20), st, name="legacy")
    return st


def _run(store: ArtifactStore, method: str, coma: ComaConfig) -> tuple[float, list[dict]]:
    m = advise(
        AdviseConfig(method=method, heuristic="mistake", coma=coma, **CHECK), "legacy", None, store
    )
    points = json.loads(store.file(m, "curves.json").read_text())["points"]
    return float(m.metrics["final_policy_return"]), points


def test_advised_network_ends_above_the_unadvised_one_only_with_the_advised_update(
    store: ArtifactStore,
) -> None:
    alone, _ = _run(store, "none", ADVISED_COMA)  # no guided step: the update is the original's
    advised, points = _run(store, "aa", ADVISED_COMA)
    original, original_points = _run(store, "aa", ComaConfig())
    assert advised > alone, (advised, alone)
    # the defect the default fixes: the original update unlearns the advice
    assert original < alone, (original, alone)
    # and the reason, from the run's own statistics: with the original update the advised
    # action's advantage is mostly <= 0 and the network rarely picks it; with the advised update
    # its weight is never negative and the network comes to agree with the teacher
    late = original_points[-1]["learning"]["advice"]
    assert late["negative"] > 0.5 and late["weight"] == pytest.approx(late["advantage"])
    assert late["agree"] < 0.25
    fixed = points[-1]["learning"]["advice"]
    assert fixed["weight"] >= -1e-6 and fixed["agree"] > late["agree"]
