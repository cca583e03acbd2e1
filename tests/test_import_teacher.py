"""`eaa import-teacher`: a torch.export program as a teacher, and the worked example of
docs/byo-env-and-teacher.md (an env from an outside package, a policy trained outside eaa).

The example package (docs/examples/eaa-corridor) is pip-installed into a temporary folder and
every stage runs on it as a subprocess, as a user would run them.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from eaa_cli.envs import EnvSpec, make
from eaa_cli.errors import ConfigError
from eaa_cli.learners.exported import ExportedPolicy
from eaa_cli.stages.import_teacher import ImportTeacherConfig, import_teacher
from eaa_cli.stages.teachers import default_learner, load_teacher
from eaa_cli.store import ArtifactStore

EXAMPLE = Path(__file__).resolve().parent.parent / "docs" / "examples" / "eaa-corridor"


class SignPolicy(torch.nn.Module):
    """USAR 4-room: the medic always triages, the engineer always digs (logits by hand)."""

    def __init__(self, n_actions: int) -> None:
        super().__init__()
        self.bias = torch.nn.Parameter(torch.zeros(2, n_actions))
        with torch.no_grad():
            self.bias[0, n_actions - 2] = 3.0
            self.bias[1, n_actions - 1] = 3.0

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.sum() * 0.0 + self.bias


def _export(module: torch.nn.Module, example: torch.Tensor, path: Path) -> Path:
    torch.export.save(torch.export.export(module, (example,)), str(path))
    return path


@pytest.fixture(scope="module")
def usar_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env = make("usar-4room")
    path = tmp_path_factory.mktemp("policy") / "policy.pt2"
    return _export(SignPolicy(env.n_actions), torch.zeros(2, env.obs_dim), path)


def test_an_exported_policy_acts_as_its_module_does(usar_policy) -> None:
    env = make("usar-4room")
    policy = ExportedPolicy.load(usar_policy, n_agents=2, obs_dim=env.obs_dim, n_actions=6)
    obs, _ = env.reset_arrays(seed=3)
    logits = policy.step_logits(obs)
    assert logits.dtype == np.float32 and logits.shape == (2, 6)
    assert logits.argmax(axis=1).tolist() == [4, 5]  # triage, dig
    policy.check(obs, source="p")  # the right shape passes


def test_import_stores_the_file_and_its_evaluation(usar_policy, tmp_path) -> None:
    store = ArtifactStore(tmp_path / "store")
    config = ImportTeacherConfig(policy=usar_policy, env="usar-4room", eval_episodes=5)
    manifest = import_teacher(config, store, name="by-hand")
    assert manifest.kind == "teacher" and manifest.stage == "import-teacher"
    stored = store.file(manifest, "policy.pt2")
    assert stored.read_bytes() == usar_policy.read_bytes()  # saved again under the same name
    info = json.loads(store.file(manifest, "teacher.json").read_text())
    assert info["learner"] == "exported" and info["env"] == "usar-4room"
    assert info["agents"] == ["medic", "engineer"] and info["obs_dim"] == 16
    # a medic that only triages and an engineer that only digs never move: no victim is reached
    # unless it starts in the medic's room
    assert 0.0 <= manifest.metrics["final_eval_mean"] <= 10.0
    loaded = load_teacher(store, "by-hand")
    assert isinstance(loaded.learner, ExportedPolicy)
    # the same program gives the same artefact from a file of another name (other bytes)
    env = make("usar-4room")
    other = _export(SignPolicy(env.n_actions), torch.zeros(2, env.obs_dim), tmp_path / "o.pt2")
    assert other.read_bytes() != usar_policy.read_bytes()
    elsewhere = ArtifactStore(tmp_path / "elsewhere")
    again = import_teacher(
        ImportTeacherConfig(policy=other, env="usar-4room", eval_episodes=5), elsewhere
    )
    assert again.id == manifest.id
    assert elsewhere.file(again, "policy.pt2").read_bytes() == stored.read_bytes()


def test_an_imported_teacher_is_distilled_and_advises(usar_policy, tmp_path) -> None:
    from eaa_cli.stages.advise import AdviseConfig, advise
    from eaa_cli.stages.distill import DistillConfig, distill

    store = ArtifactStore(tmp_path / "store")
    teacher = import_teacher(
        ImportTeacherConfig(policy=usar_policy, env="usar-4room", eval_episodes=3), store
    )
    tree = distill(
        DistillConfig(iterations=1, samples=200, teacher_episodes=5, rollouts=2, eval_episodes=3),
        teacher.id,
        store,
    )
    assert tree.metrics["fidelity"] == pytest.approx(1.0)  # a constant policy is easy to copy
    run = advise(
        AdviseConfig(
            method="eaa", heuristic="early", episodes=6, eval_every=3, eval_episodes=2, seed=0
        ),
        teacher.id,
        tree.id,
        store,
    )
    assert run.metrics["n_advice"] > 0


def test_a_policy_of_the_wrong_shape_is_refused_before_anything_is_written(tmp_path) -> None:
    env = make("usar-4room")
    path = _export(torch.nn.Linear(env.obs_dim, 7), torch.zeros(2, env.obs_dim), tmp_path / "p.pt2")
    store = ArtifactStore(tmp_path / "store")
    with pytest.raises(ConfigError, match=r"returns shape \(2, 7\) .* must return \(2, 6\) logits"):
        import_teacher(ImportTeacherConfig(policy=path, env="usar-4room"), store)
    narrow = _export(torch.nn.Linear(5, 6), torch.zeros(2, 5), tmp_path / "narrow.pt2")
    with pytest.raises(ConfigError, match=r"does not accept \(2, 16\) float32 observations"):
        import_teacher(ImportTeacherConfig(policy=narrow, env="usar-4room"), store)
    assert not (tmp_path / "store" / "teacher").exists() or not any(
        (tmp_path / "store" / "teacher").iterdir()
    )


def test_files_that_are_not_exported_programs_are_one_line_errors(tmp_path, cli) -> None:
    script = tmp_path / "policy.py"
    script.write_text("print('hi')\n")
    module = torch.jit.script(torch.nn.Linear(16, 6))
    jit = tmp_path / "policy.pt"
    torch.jit.save(module, str(jit))
    for path, expected in (
        (script, f"error: {script} is not a torch.export program (not a zip archive); save"),
        (jit, f"error: {jit} is a TorchScript file (torch.jit is deprecated); export the"),
    ):
        result = cli("import-teacher", str(path), "--env", "usar-4room", store=tmp_path / "s")
        assert result.exit_code != 0
        assert result.output.startswith(expected), result.output
        assert result.output.count("\n") == 1
    assert not (tmp_path / "s" / "teacher").exists()


def test_nn_pretrain_needs_a_trained_teacher(usar_policy, tmp_path) -> None:
    from eaa_cli.stages.transfer import TransferConfig, transfer

    store = ArtifactStore(tmp_path / "store")
    teacher = import_teacher(
        ImportTeacherConfig(policy=usar_policy, env="usar-4room", eval_episodes=2), store
    )
    config = TransferConfig(method="nn-pretrain", target_env="usar-4room-rubble3", episodes=2)
    with pytest.raises(ConfigError, match="is an imported policy .* trained with `eaa train"):
        transfer(config, store, teacher=teacher.id)


def test_an_env_names_its_learner(monkeypatch) -> None:
    import eaa_cli.stages.teachers as teachers

    base = {"entry_point": "m:Env", "config_entry_point": "m:Config", "family": "newfam"}
    specs = {
        "newfam-ppo": EnvSpec(id="newfam-ppo", learner="ppo", **base),
        "newfam-none": EnvSpec(id="newfam-none", **base),
        "newfam-bad": EnvSpec(id="newfam-bad", learner="dqn", **base),
    }
    monkeypatch.setattr(teachers, "spec", specs.__getitem__)
    assert default_learner("newfam-ppo") == "ppo"
    with pytest.raises(ConfigError, match="has no default learner; pass one of coma, ppo"):
        default_learner("newfam-none")
    with pytest.raises(ConfigError, match=r"learner 'dqn'; EnvSpec\(learner=...\) must be"):
        default_learner("newfam-bad")


# --- the worked example of docs/byo-env-and-teacher.md ------------------------------------------


@pytest.fixture(scope="module")
def example_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The example package pip-installed into a folder on PYTHONPATH (its entry point included)."""
    site = tmp_path_factory.mktemp("site")
    source = tmp_path_factory.mktemp("src") / EXAMPLE.name  # pip builds in the source folder
    shutil.copytree(EXAMPLE, source)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(site),
            str(source),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    path = os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path}


def _eaa(env: dict[str, str], store: Path, *args: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-m", "eaa_cli.cli", "--store", str(store), *args, "--json"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    result: dict = json.loads(done.stdout)
    return result


def test_the_example_package_registers_an_env_that_passes_the_contract(example_env) -> None:
    """The example's entry point registers corridor-v0, and the env passes PettingZoo's checker
    and eaa's array path (the full worked example is the slow test below)."""
    code = (
        "from pettingzoo.test import parallel_api_test\n"
        "from eaa_cli.envs import make, spec\n"
        "env = make('corridor-v0')\n"
        "parallel_api_test(env, num_cycles=100)\n"
        "obs, masks = env.reset_arrays(seed=1)\n"
        "assert obs.shape == (1, env.obs_dim) and masks.tolist() == [[1, 1, 1]]\n"
        "print(spec('corridor-v0').learner, len(env.feature_names), env.state().shape)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=example_env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1].split() == ["coma", "9", "(9,)"]  # after the checker's line


@pytest.mark.slow
def test_the_worked_example_a_torch_policy_advises_a_student_that_learns(
    example_env, tmp_path
) -> None:
    """docs/byo-env-and-teacher.md, shortened: the students' own networks, advised, end above
    the unadvised one with the same seed."""
    policy = tmp_path / "policy.pt2"
    trained = subprocess.run(
        [sys.executable, str(EXAMPLE / "train_torch_policy.py"), str(policy)],
        env=example_env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert trained.returncode == 0, trained.stderr
    store = tmp_path / "store"
    teacher = _eaa(
        example_env,
        store,
        "import-teacher",
        str(policy),
        "--env",
        "corridor-v0",
        "--eval-episodes",
        "20",
    )
    assert teacher["metrics"]["final_eval_mean"] == 10.0
    tree = _eaa(example_env, store, "distill", "--teacher", teacher["id"], "--iterations", "2")
    assert tree["metrics"]["fidelity"] == 1.0
    common = [
        "--teacher",
        teacher["id"],
        "--episodes",
        "150",
        "--set",
        "coma.epsilon_anneal=0.0002",
    ]
    eaa = _eaa(
        example_env, store, "advise", *common, "--tree", tree["id"], "--heuristic", "mistake"
    )
    alone = _eaa(example_env, store, "advise", *common, "--method", "none")
    assert eaa["metrics"]["final_policy_return"] > alone["metrics"]["final_policy_return"]
    assert eaa["metrics"]["n_reuse"] > eaa["metrics"]["n_advice"] > 0
