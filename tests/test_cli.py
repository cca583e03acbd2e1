"""The `eaa` command line: happy paths, --json, and one-line errors for bad input."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from eaa_cli.store import ArtifactStore

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"
LEGACY_4ROOM = REFERENCE / "usar_legacy_teachers" / "Simple_4_Room"

TINY = ["--env", "usar-4room-norubble", "--episodes", "30", "--eval-every", "10"]
TINY += ["--eval-episodes", "5", "--seed", "3"]


def store_contents(store: Path) -> list[str]:
    if not store.exists():
        return []
    return sorted(str(p.relative_to(store)) for p in store.rglob("*") if ".locks" not in p.parts)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, cli) -> tuple[Path, str]:
    store = tmp_path_factory.mktemp("store")
    result = cli("train-teacher", *TINY, "--name", "tiny", "--json", store=store)
    assert result.exit_code == 0, result.output
    manifest = json.loads(result.stdout)
    return store, manifest["id"]


def test_train_teacher_json_manifest(trained) -> None:
    store, teacher_id = trained
    manifest = ArtifactStore(store).resolve("tiny", kind="teacher")
    assert manifest.id == teacher_id
    assert manifest.stage == "train-teacher"
    assert manifest.config["episodes"] == 30 and manifest.config["env"] == "usar-4room-norubble"
    assert set(manifest.outputs) == {"policy.pt", "teacher.json", "curve.json", "events.mcap"}
    curve = json.loads(ArtifactStore(store).file(manifest, "curve.json").read_text())
    assert [p["episode"] for p in curve] == [0, 10, 20, 30]
    assert manifest.metrics["final_eval_mean"] == curve[-1]["mean_return"]


def test_train_teacher_rerun_reuses_same_id(trained, cli) -> None:
    store, teacher_id = trained
    before = store_contents(store)
    result = cli("train-teacher", *TINY, store=store)
    assert result.exit_code == 0, result.output
    assert teacher_id in result.stdout
    assert store_contents(store) == before


def test_evaluate_teacher(trained, cli) -> None:
    store, teacher_id = trained
    result = cli("evaluate", "tiny", "--episodes", "7", "--json", store=store)
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["artifact_id"] == teacher_id and report["n_episodes"] == 7
    assert len(report["returns"]) == 7
    assert report["mean_return"] == pytest.approx(sum(report["returns"]) / 7)
    again = json.loads(cli("evaluate", "tiny", "--episodes", "7", "--json", store=store).stdout)
    assert again["returns"] == report["returns"]  # same seed, same episodes


def test_artifacts_commands(trained, cli) -> None:
    store, teacher_id = trained
    listed = json.loads(cli("artifacts", "list", "--json", store=store).stdout)
    assert [a["id"] for a in listed] == [teacher_id] and listed[0]["names"] == ["tiny"]
    shown = json.loads(cli("artifacts", "show", teacher_id[:6], "--json", store=store).stdout)
    assert shown["id"] == teacher_id and shown["kind"] == "teacher"
    verified = cli("artifacts", "verify", store=store)
    assert verified.exit_code == 0 and "1 ok, 0 damaged" in verified.stdout
    lineage = json.loads(cli("artifacts", "lineage", "tiny", "--json", store=store).stdout)
    assert lineage["id"] == teacher_id and lineage["children"] == []
    table = cli("artifacts", "list", store=store)
    assert table.exit_code == 0 and teacher_id in table.stdout


def test_logs_summary_and_show(trained, cli) -> None:
    store, _ = trained
    summary = json.loads(cli("logs", "summary", "tiny", "--json", store=store).stdout)
    assert summary["counts"]["/episode"] == 30 and summary["counts"]["/eval"] == 4
    shown = cli("logs", "show", "tiny", "--channel", "eval", store=store)
    assert shown.exit_code == 0, shown.output
    assert len(shown.stdout.strip().splitlines()) == 4
    one = json.loads(cli("logs", "show", "tiny", "--episode", "3", "--json", store=store).stdout)
    assert [(e["topic"], e["episode"]) for e in one] == [("/episode", 3)]
    assert one[0]["episode_return"] == summary_returns(store)[3]


def summary_returns(store: Path) -> list[float]:
    from eaa_cli.events import read_events

    path = ArtifactStore(store).file(ArtifactStore(store).resolve("tiny"), "events.mcap")
    return [e["episode_return"] for _, e in read_events(path, topics="/episode")]


def test_envs_list_json(cli) -> None:
    rows = json.loads(cli("envs", "list", "--json").stdout)
    by_id = {r["id"]: r for r in rows}
    assert {"usar-4room", "usar-4room-norubble", "usar-4room-rubble3", "usar-14room"} <= set(by_id)
    assert by_id["usar-4room"]["obs_dim"] == 16 and by_id["usar-14room"]["n_actions"] == 10
    assert by_id["usar-4room"]["feature_names"][6] == "room 1: medic here"


# --- bad input: one line, exit 1 (or 2 for usage), no traceback, store untouched ------------------
def assert_one_line_error(result, message: str, code: int = 1) -> None:
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    assert result.stderr.strip() == f"error: {message}"


def test_unknown_env_is_one_line_error(tmp_path, cli) -> None:
    result = cli("train-teacher", "--env", "usar-4rom", "--episodes", "5", store=tmp_path)
    assert result.exit_code == 1
    assert "unknown env id 'usar-4rom'. Did you mean 'usar-4room'?" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert store_contents(tmp_path) == []


def test_zero_episodes_is_usage_error(tmp_path, cli) -> None:
    result = cli("train-teacher", "--episodes", "0", store=tmp_path)
    assert result.exit_code == 2
    assert store_contents(tmp_path) == []


def test_unknown_artifact(tmp_path, cli) -> None:
    result = cli("evaluate", "nosuch", "--env", "usar-4room", store=tmp_path)
    assert_one_line_error(
        result, f"no artefact 'nosuch' in {tmp_path}; list them with `eaa artifacts list`"
    )


def test_wrong_kind_for_logs_and_evaluate(tmp_path, cli) -> None:
    store = ArtifactStore(tmp_path)
    with store.build(
        kind="figure", stage="plot", config={"seed": 0}, inputs=[], seed=0, command=[]
    ) as b:
        (b.dir / "fig.png").write_bytes(b"png")
    figure_id = b.manifest.id
    result = cli("evaluate", figure_id, store=tmp_path)
    assert result.exit_code == 1 and "is a figure, which cannot be evaluated" in result.stderr
    result = cli("logs", "summary", figure_id, store=tmp_path)
    assert_one_line_error(
        result, f"artefact {figure_id} (figure) has no event log; pass a teacher or run id"
    )


def test_tampered_teacher_is_refused(trained, tmp_path, cli) -> None:
    src, teacher_id = trained
    import shutil

    store = tmp_path / "copy"
    shutil.copytree(src, store)
    policy = ArtifactStore(store).path(teacher_id) / "policy.pt"
    os.chmod(policy, 0o644)
    data = bytearray(policy.read_bytes())
    data[-10] ^= 0xFF
    policy.write_bytes(bytes(data))
    result = cli("evaluate", teacher_id, store=store)
    assert_one_line_error(
        result,
        f"artefact {teacher_id}: policy.pt does not match its manifest sha256 (the file was "
        f"changed or damaged); run `eaa artifacts verify {teacher_id}` and rebuild it with --force",
    )
    verified = cli("artifacts", "verify", teacher_id, store=store)
    assert verified.exit_code == 1 and "sha256 mismatch policy.pt" in verified.stdout


def test_evaluate_on_incompatible_env(trained, cli) -> None:
    store, teacher_id = trained
    result = cli("evaluate", "tiny", "--env", "usar-14room", store=store)
    assert_one_line_error(
        result,
        f"teacher {teacher_id} was trained on usar-4room-norubble (obs 16, 6 actions) and cannot "
        "act in usar-14room (obs 56, 10 actions); pass an --env with the same layout",
    )


def test_import_legacy_missing_files(tmp_path, cli) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    result = cli("import-legacy-teacher", str(empty), store=tmp_path / "store")
    assert_one_line_error(
        result,
        f"{empty / 'rnn_params.pkl'} not found; pass the directory that holds the original "
        "rnn_params.pkl and critic_params.pkl (e.g. .../Simple_4_Room/no_rubble)",
    )
    assert store_contents(tmp_path / "store") == []


@pytest.mark.skipif(not LEGACY_4ROOM.exists(), reason="../shared/reference is absent")
def test_import_legacy_teacher(tmp_path, cli) -> None:
    result = cli(
        "import-legacy-teacher",
        str(LEGACY_4ROOM / "no_rubble"),
        "--env",
        "usar-4room-norubble",
        "--eval-episodes",
        "100",
        "--name",
        "legacy",
        "--json",
        store=tmp_path,
    )
    assert result.exit_code == 0, result.output
    manifest = json.loads(result.stdout)
    assert manifest["kind"] == "teacher" and manifest["stage"] == "import-legacy-teacher"
    assert manifest["metrics"]["final_eval_mean"] >= 9.5
    wrong = cli(
        "import-legacy-teacher",
        str(LEGACY_4ROOM / "no_rubble"),
        "--env",
        "usar-14room",
        store=tmp_path,
    )
    assert wrong.exit_code == 1 and "do not fit usar-14room" in wrong.stderr


def test_version_and_help(cli) -> None:
    assert "eaa 0.1.0" in cli("--version").stdout
    help_text = cli("train-teacher", "--help").stdout
    assert "--resume" in help_text and "--eval-every" in help_text


def test_real_subprocess(tmp_path) -> None:
    """The console entry point works as a real process, with a real exit code on bad input."""
    cmd = [sys.executable, "-m", "eaa_cli.cli", "--store", str(tmp_path)]
    ok = subprocess.run([*cmd, "envs", "list", "--json"], capture_output=True, text=True)
    assert ok.returncode == 0 and json.loads(ok.stdout)[0]["id"] == "usar-4room"
    bad = subprocess.run([*cmd, "artifacts", "show", "zzzz"], capture_output=True, text=True)
    assert bad.returncode == 1
    assert bad.stderr.strip() == (
        f"error: no artefact 'zzzz' in {tmp_path}; list them with `eaa artifacts list`"
    )


def test_env_set_reaches_the_env_and_the_id(tmp_path: Path, cli) -> None:
    result = cli("train-teacher", *TINY, "--env-set", "episode_limit=20", "--json", store=tmp_path)
    assert result.exit_code == 0, result.output
    manifest = json.loads(result.stdout)
    assert manifest["config"]["env_overrides"] == {"episode_limit": 20}
    plain = json.loads(cli("train-teacher", *TINY, "--json", store=tmp_path).stdout)
    assert plain["id"] != manifest["id"]


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("episode_limit", "error: --env-set must be KEY=VALUE, e.g. --env-set port=6000; got"),
        ("rooms=3", "error: unknown option 'rooms' for env 'usar-4room-norubble'. Valid: layout"),
    ],
)
def test_env_set_bad_input_is_one_line(tmp_path: Path, value: str, message: str, cli) -> None:
    result = cli("train-teacher", *TINY, "--env-set", value, store=tmp_path)
    assert result.exit_code == 1
    assert result.output.startswith(message) and result.output.count("\n") == 1
    assert not [p for p in tmp_path.rglob("*") if p.is_file() and ".locks" not in p.parts]


def test_advise_and_transfer_build_their_stages_default_students(monkeypatch, cli) -> None:
    """Without guided-step options the CLI passes each stage's default student (transfer: per
    method); each option given replaces only its own field."""
    import eaa_cli.stages.advise
    import eaa_cli.stages.transfer
    from eaa_cli.stages.advise import ADVISED_COMA, TRANSFER_COMA
    from eaa_cli.stages.transfer import CONTINUE_COMA, CONTINUE_DECAY

    seen: list = []

    def capture(config, *args, **kwargs):
        seen.append(config)
        raise KeyboardInterrupt  # stop before any work

    monkeypatch.setattr(eaa_cli.stages.advise, "advise", capture)
    monkeypatch.setattr(eaa_cli.stages.transfer, "transfer", capture)
    cli("advise", "--teacher", "t", store=Path("unused"))
    cli("advise", "--teacher", "t", "--imitation", "0.5", store=Path("unused"))
    base = ["transfer", "--target-env", "usar-4room-rubble3"]
    cli(*base, "--teacher", "t", store=Path("unused"))
    cli(*base, "--from-run", "r", "--method", "continue", store=Path("unused"))
    cli(*base, "--from-run", "r", "--method", "continue", "--decay", "1", store=Path("unused"))
    cli(*base, "--teacher", "t", "--guided-advantage", "nonnegative", store=Path("unused"))
    cli("advise", "--teacher", "t", "--advice-replay", "500", store=Path("unused"))
    assert [c.coma for c in seen] == [
        ADVISED_COMA,
        dataclasses.replace(ADVISED_COMA, guided_imitation=0.5),
        TRANSFER_COMA,
        CONTINUE_COMA,
        CONTINUE_COMA,
        dataclasses.replace(TRANSFER_COMA, guided_advantage="nonnegative"),
        dataclasses.replace(ADVISED_COMA, advice_replay=500),
    ]
    assert [c.reuse_decay for c in seen[2:6]] == [1.0, CONTINUE_DECAY, 1.0, 1.0]


@pytest.mark.parametrize("bad", ["a/b", ".hidden", "0123456789ab"])
def test_a_bad_name_is_refused_before_any_work(tmp_path: Path, bad: str, cli) -> None:
    # 100,000 episodes: were the name checked after the build, this would not return for minutes
    result = cli("train-teacher", *TINY, "--episodes", "100000", "--name", bad, store=tmp_path)
    assert result.exit_code == 1
    assert result.stderr.strip().startswith("error: an artefact name must be 1-100 characters")
    assert [p for p in store_contents(tmp_path) if not p.startswith(".")] == []


def test_ctrl_c_names_how_to_continue(tmp_path: Path, monkeypatch, cli) -> None:
    import eaa_cli.stages.train_teacher
    import eaa_cli.sweep

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(eaa_cli.stages.train_teacher, "train_teacher", interrupted)
    monkeypatch.setattr(eaa_cli.sweep, "run_plan", interrupted)
    teacher = cli("train-teacher", *TINY, store=tmp_path)
    assert teacher.exit_code == 130
    assert teacher.stderr.strip() == "interrupted; continue with the same command and --resume"
    sweep = cli("sweep", "fig7", "--scale", "quick", "--jobs", "1", store=tmp_path)
    assert sweep.exit_code == 130, sweep.output
    assert sweep.stderr.strip().splitlines()[-1] == (
        "interrupted; rerun the same command to continue (finished cells are kept)"
    )


def test_a_mistyped_store_is_refused_by_commands_that_only_read(tmp_path: Path, cli) -> None:
    typo = tmp_path / "artifcats"
    for args in (("artifacts", "list"), ("artifacts", "verify"), ("logs", "summary", "x")):
        result = cli(*args, store=typo)
        assert result.exit_code == 1, (args, result.output)
        assert result.stderr.strip() == (
            f"error: no artefact store at {typo}; check --store (or EAA_STORE), or build an "
            "artefact into it first"
        )
    assert not typo.exists()


def test_the_advice_replay_help_states_the_stages_defaults() -> None:
    """The CLI does not import the stages (torch) to print its help, so the per-stage defaults of
    ``--advice-replay`` are written in the help text; they must be the stages' own."""
    import re

    from eaa_cli.cli.students import AdviceReplayOpt
    from eaa_cli.stages.advise import ADVISED_COMA, TRANSFER_COMA
    from eaa_cli.stages.transfer import CONTINUE_COMA

    help_text = AdviceReplayOpt.__metadata__[0].help
    found = re.search(r"default: advise (\d+), transfer (\d+)\)", help_text)
    assert found is not None, help_text
    assert int(found.group(1)) == ADVISED_COMA.advice_replay
    assert int(found.group(2)) == TRANSFER_COMA.advice_replay == CONTINUE_COMA.advice_replay
