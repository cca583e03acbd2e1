"""Tests of the content-addressed artefact store (eaa_cli/store.py; DESIGN.md §3, STYLE rule 16)."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import multiprocessing
import os
import platform
import time
from pathlib import Path

import numpy as np
import pytest

import eaa_cli
from eaa_cli import sources
from eaa_cli.errors import (
    ArtifactNotFoundError,
    ConfigError,
    CorruptArtifactError,
    WrongArtifactKindError,
)
from eaa_cli.numerics import current_cpu_kernels
from eaa_cli.sources import stage_source_digest
from eaa_cli.store import (
    ArtifactStore,
    Manifest,
    artifact_id,
    canonical_json,
    file_sha256,
    is_stale,
)
from eaa_cli.store import artifacts as store_artifacts
from eaa_cli.store import manifest as store_manifest

TEACHER_ID = "a1b2c3d4e5f6"


@pytest.fixture
def store(tmp_path: Path) -> ArtifactStore:
    return ArtifactStore(str(tmp_path / "artifacts"))


def _build(
    store: ArtifactStore,
    *,
    kind: str = "teacher",
    stage: str = "train-teacher",
    config: dict | None = None,
    inputs: tuple[str, ...] = (),
    files: dict[str, bytes] | None = None,
    metrics: dict | None = None,
    force: bool = False,
) -> Manifest:
    config = {"seed": 0, "lr": 0.1} if config is None else config
    files = {"model.pt": b"weights"} if files is None else files
    with store.build(
        kind=kind,
        stage=stage,
        config=config,
        inputs=list(inputs),
        seed=config.get("seed"),
        command=["eaa", stage],
        force=force,
    ) as b:
        if not b.reused:
            for rel, data in files.items():
                (b.dir / rel).parent.mkdir(parents=True, exist_ok=True)
                (b.dir / rel).write_bytes(data)
            b.metrics = dict(metrics or {})
    assert b.manifest is not None
    return b.manifest


def _fix(artifact: str) -> str:
    return f"run `eaa artifacts verify {artifact}` and rebuild it with --force"


# --- ids and canonical JSON -----------------------------------------------------------------------


def test_canonical_json_is_sorted_and_compact() -> None:
    import numpy as np

    obj = {"b": (1, 2), "a": {"z": np.float32(0.5), "y": {3, 1}}, "p": Path("x/y"), "n": None}
    assert canonical_json(obj) == '{"a":{"y":[1,3],"z":0.5},"b":[1,2],"n":null,"p":"x/y"}'
    with pytest.raises(TypeError, match="object is not JSON-serialisable"):
        canonical_json({"f": object()})


def test_artifact_id_is_sha256_of_canonical_key() -> None:
    text = (
        '{"code_version":"0.1.0","config":{"max_depth":8,"seed":0},'
        '"inputs":["a1b2c3d4e5f6"],"stage":"distill"}'
    )
    expected = hashlib.sha256(text.encode()).hexdigest()[:12]
    got = artifact_id("distill", {"seed": 0, "max_depth": 8}, [TEACHER_ID], "0.1.0")
    assert got == expected
    assert len(got) == 12 and all(c in "0123456789abcdef" for c in got)


def test_artifact_id_ignores_key_order_and_repeats() -> None:
    a = artifact_id("distill", {"seed": 0, "opt": {"lr": 0.1, "eps": 1e-5}}, [TEACHER_ID], "0.1.0")
    b = artifact_id("distill", {"opt": {"eps": 1e-5, "lr": 0.1}, "seed": 0}, (TEACHER_ID,), "0.1.0")
    assert a == b
    assert a == artifact_id(
        "distill", {"seed": 0, "opt": {"lr": 0.1, "eps": 1e-5}}, [TEACHER_ID], "0.1.0"
    )


BASE = ("distill", {"seed": 0, "max_depth": 8}, [TEACHER_ID, "0123456789ab"], "0.1.0")


@pytest.mark.parametrize(
    "changed",
    [
        ("advise", BASE[1], BASE[2], BASE[3]),
        (BASE[0], {"seed": 1, "max_depth": 8}, BASE[2], BASE[3]),
        (BASE[0], {"seed": 0, "max_depth": 9}, BASE[2], BASE[3]),
        (BASE[0], {"seed": 0, "max_depth": 8, "extra": None}, BASE[2], BASE[3]),
        (BASE[0], {"seed": 0, "max_depth": 8.0}, BASE[2], BASE[3]),
        (BASE[0], BASE[1], list(reversed(BASE[2])), BASE[3]),
        (BASE[0], BASE[1], BASE[2][:1], BASE[3]),
        (BASE[0], BASE[1], BASE[2], "0.1.1"),
    ],
    ids=["stage", "seed", "value", "new-key", "int-vs-float", "input-order", "inputs", "version"],
)
def test_artifact_id_changes_with_any_input(changed: tuple) -> None:
    assert artifact_id(*changed) != artifact_id(*BASE)


def test_created_time_never_enters_the_id(store: ArtifactStore, monkeypatch) -> None:
    monkeypatch.setattr(store_artifacts, "utc_now", lambda: "2020-01-01T00:00:00Z")
    first = _build(store)
    monkeypatch.setattr(store_artifacts, "utc_now", lambda: "2031-06-30T23:59:59Z")
    second = _build(store, force=True)
    assert (
        first.id
        == second.id
        == artifact_id("train-teacher", {"seed": 0, "lr": 0.1}, [], eaa_cli.__version__)
    )
    assert (first.created_utc, second.created_utc) == (
        "2020-01-01T00:00:00Z",
        "2031-06-30T23:59:59Z",
    )


# --- building -------------------------------------------------------------------------------------


def test_build_commits_a_complete_manifest(store: ArtifactStore) -> None:
    files = {"model.pt": b"\x00\x01weights", "curves/train.csv": b"episode,return\n0,1.5\n"}
    config = {"seed": 7, "env": "usar-4room", "hidden": (64, 64)}
    m = _build(store, config=config, files=files, metrics={"final_return": 9.75})

    assert m.schema == "eaa.manifest/2"
    body = {k: v for k, v in json.loads(m.to_json()).items() if k != "digest"}
    assert m.digest == {"sha256": hashlib.sha256(canonical_json(body).encode()).hexdigest()}
    assert m.id == artifact_id("train-teacher", config, [], eaa_cli.__version__)
    assert (m.kind, m.stage, m.seed, m.inputs) == ("teacher", "train-teacher", 7, [])
    assert m.config == {"seed": 7, "env": "usar-4room", "hidden": [64, 64]}
    assert m.metrics == {"final_return": 9.75}
    assert m.command == ["eaa", "train-teacher"]
    assert m.outputs == {
        rel: {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
        for rel, data in sorted(files.items())
    }
    assert list(m.outputs) == ["curves/train.csv", "model.pt"]
    assert m.code["package"] == "eaa" and m.code["version"] == eaa_cli.__version__
    assert m.code["git_commit"] is None or len(m.code["git_commit"]) == 40
    assert m.libraries["python"] == platform.python_version()
    for lib in ("numpy", "torch", "scikit-learn", "pettingzoo", "gymnasium", "mcap"):
        assert m.libraries[lib] == importlib.metadata.version(lib)
    assert isinstance(m.wall_time_s, float) and m.wall_time_s >= 0.0
    assert isinstance(m.cpu_time_s, float) and 0.0 <= m.cpu_time_s

    directory = store.root / "teacher" / m.id
    assert store.path(m) == directory == store.path(m.id)
    assert (directory / "manifest.json").read_text() == m.to_json() + "\n"
    assert json.loads((directory / "manifest.json").read_text())["id"] == m.id
    assert (directory / "curves" / "train.csv").read_bytes() == files["curves/train.csv"]
    assert store.resolve(m.id) == m
    assert Manifest.from_json(m.to_json()) == m
    assert list((store.root / ".tmp").iterdir()) == []
    assert store.exists(m.id) and not store.exists("ffffffffffff")


def test_build_reuses_an_existing_artefact(store: ArtifactStore) -> None:
    first = _build(store, files={"model.pt": b"v1"})
    manifest_file = store.root / "teacher" / first.id / "manifest.json"
    mtime_ns = manifest_file.stat().st_mtime_ns

    with store.build(
        kind="teacher",
        stage="train-teacher",
        config={"lr": 0.1, "seed": 0},
        inputs=[],
        seed=0,
        command=["eaa", "again"],
    ) as b:
        assert b.id == first.id
        assert b.reused is True
        assert b.manifest == first
        with pytest.raises(RuntimeError, match="nothing to write"):
            _ = b.dir
    assert manifest_file.stat().st_mtime_ns == mtime_ns
    assert store.resolve(first.id).command == ["eaa", "train-teacher"]
    assert [m.id for m in store.list()] == [first.id]


def test_force_rebuilds_in_place(store: ArtifactStore) -> None:
    first = _build(store, files={"model.pt": b"v1", "old.txt": b"stale"}, metrics={"v": 1})
    second = _build(store, files={"model.pt": b"v2!"}, metrics={"v": 2}, force=True)
    assert second.id == first.id
    assert second.metrics == {"v": 2}
    assert second.outputs == {
        "model.pt": {"sha256": hashlib.sha256(b"v2!").hexdigest(), "bytes": 3}
    }
    directory = store.path(second)
    assert sorted(p.name for p in directory.iterdir()) == ["manifest.json", "model.pt"]
    assert (directory / "model.pt").read_bytes() == b"v2!"
    assert list((store.root / ".tmp").iterdir()) == []
    assert store.verify(first.id)[0].ok


def test_build_resolves_inputs_to_full_ids(store: ArtifactStore) -> None:
    teacher = _build(store)
    store.set_name("best-teacher", teacher.id)
    by_alias = _build(store, kind="tree", stage="distill", inputs=("best-teacher",))
    by_prefix = _build(store, kind="tree", stage="distill", inputs=(teacher.id[:6],))
    assert by_alias.inputs == [teacher.id]
    assert by_alias == by_prefix
    with pytest.raises(ArtifactNotFoundError, match="no artefact 'nosuch'"):
        _build(store, kind="tree", stage="distill", inputs=("nosuch",))


def test_build_requires_the_seed_in_the_config(store: ArtifactStore) -> None:
    with pytest.raises(ValueError, match=r"seed=3 must also be config\['seed'\]"):
        with store.build(
            kind="teacher", stage="s", config={"lr": 1}, inputs=[], seed=3, command=[]
        ):
            pass
    assert not (store.root / "teacher").exists()


def test_manifest_json_is_reserved(store: ArtifactStore) -> None:
    with pytest.raises(ValueError, match="manifest.json is written by the store"):
        _build(store, files={"manifest.json": b"{}"})
    assert not (store.root / "teacher").exists()
    assert list((store.root / ".tmp").iterdir()) == []


# --- atomicity ------------------------------------------------------------------------------------


def test_exception_leaves_nothing_but_the_scratch(store: ArtifactStore) -> None:
    config = {"seed": 0, "n_iters": 10}
    expected_id = artifact_id("distill", config, [], eaa_cli.__version__)
    with pytest.raises(KeyboardInterrupt):
        with store.build(
            kind="tree", stage="distill", config=config, inputs=[], seed=0, command=[]
        ) as b:
            assert b.id == expected_id
            (b.dir / "tree.pkl").write_bytes(b"half")
            (b.scratch / "iter_004.ckpt").write_bytes(b"checkpoint")
            raise KeyboardInterrupt
    assert not (store.root / "tree" / expected_id).exists()
    assert list((store.root / ".tmp").iterdir()) == []
    assert store.list() == []
    scratch = store.root / ".scratch" / expected_id
    assert (scratch / "iter_004.ckpt").read_bytes() == b"checkpoint"

    # the resumed build finds its checkpoint under the same id, and committing deletes it
    with store.build(
        kind="tree", stage="distill", config=config, inputs=[], seed=0, command=[]
    ) as b:
        assert (b.scratch / "iter_004.ckpt").read_bytes() == b"checkpoint"
        (b.dir / "tree.pkl").write_bytes(b"full")
    assert not scratch.exists()
    assert store.file(b.manifest, "tree.pkl").read_bytes() == b"full"


def test_crash_debris_is_invisible_and_collected(store: ArtifactStore) -> None:
    kept = _build(store)
    crashed_id = artifact_id("distill", {"seed": 0}, [], eaa_cli.__version__)
    debris = store.root / ".tmp" / f"{crashed_id}.99999.deadbeef"
    (debris / "sub").mkdir(parents=True)
    (debris / "sub" / "tree.pkl").write_bytes(b"x" * 100)
    (store.root / ".locks").mkdir(exist_ok=True)
    (store.root / ".locks" / f"{crashed_id}.lock").write_bytes(b"")
    (store.root / "README.md").write_text("my notes\n")

    assert [m.id for m in store.list()] == [kept.id]
    with pytest.raises(ArtifactNotFoundError):
        store.resolve(crashed_id)
    assert not store.exists(crashed_id)

    preview = store.gc(dry_run=True)
    assert preview.dry_run and preview.tmp == (debris.name,)
    assert debris.exists()
    assert sorted(preview.locks) == sorted([f"{crashed_id}.lock", f"{kept.id}.lock"])

    report = store.gc()
    assert report.tmp == (debris.name,)
    assert report.bytes_freed == 100
    assert f"{crashed_id}.lock" in report.locks
    assert report.artifacts == () and report.aliases == ()
    assert list((store.root / ".tmp").iterdir()) == []
    assert list((store.root / ".locks").iterdir()) == []
    assert (store.root / "README.md").read_text() == "my notes\n"
    assert store.verify(kept.id)[0].ok


def test_gc_spares_a_build_in_progress(store: ArtifactStore) -> None:
    with store.build(
        kind="run", stage="advise", config={"seed": 1}, inputs=[], seed=1, command=[]
    ) as b:
        (b.dir / "curve.csv").write_bytes(b"1,2\n")
        report = store.gc()
        assert report.tmp == () and report.locks == ()
        assert (b.dir / "curve.csv").exists()
    assert store.verify(b.id)[0].ok


# --- concurrency ----------------------------------------------------------------------------------


def _slow_build_worker(root: str, barrier, queue) -> None:
    """Spawned twice at once: build the same id, writing its payload slowly."""
    store = ArtifactStore(root)
    barrier.wait(timeout=60)
    with store.build(
        kind="run", stage="slow", config={"n": 10}, inputs=[], seed=None, command=["test"]
    ) as b:
        if not b.reused:
            with open(b.dir / "payload.bin", "wb") as fh:
                for i in range(10):
                    fh.write(bytes([i]) * 1000)
                    fh.flush()
                    time.sleep(0.05)
            b.metrics = {"builder_pid": os.getpid()}
    queue.put((os.getpid(), b.reused, b.id, b.manifest.metrics))


def test_two_processes_build_the_same_id_once(store: ArtifactStore) -> None:
    ctx = multiprocessing.get_context("spawn")
    barrier = ctx.Barrier(2)
    queue = ctx.Queue()
    procs = [
        ctx.Process(target=_slow_build_worker, args=(str(store.root), barrier, queue))
        for _ in range(2)
    ]
    for p in procs:
        p.start()
    results = [queue.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0

    assert sorted(reused for _pid, reused, _id, _metrics in results) == [False, True]
    builder_pid = next(pid for pid, reused, _id, _metrics in results if not reused)
    assert {i for _pid, _reused, i, _metrics in results} == {
        artifact_id("slow", {"n": 10}, [], eaa_cli.__version__)
    }
    assert all(metrics == {"builder_pid": builder_pid} for *_rest, metrics in results)
    (result,) = store.verify()
    assert result.ok
    payload = store.file(store.resolve(result.id), "payload.bin").read_bytes()
    assert payload == b"".join(bytes([i]) * 1000 for i in range(10))
    assert list((store.root / ".tmp").iterdir()) == []


# --- verification ---------------------------------------------------------------------------------


def test_verify_reports_tampered_missing_and_extra_files(store: ArtifactStore) -> None:
    good = _build(store, config={"seed": 0})
    bad = _build(store, config={"seed": 1}, files={"a.bin": b"abc", "b.bin": b"def"})
    directory = store.path(bad)
    data = bytearray((directory / "a.bin").read_bytes())
    data[1] ^= 0x01  # same size, one flipped bit
    (directory / "a.bin").write_bytes(bytes(data))
    (directory / "b.bin").unlink()
    (directory / "notes.txt").write_text("added by hand")

    results = {r.id: r for r in store.verify()}
    assert results[good.id].ok
    r = results[bad.id]
    assert not r.ok
    assert (r.mismatched, r.missing, r.extra, r.error) == (
        ("a.bin",),
        ("b.bin",),
        ("notes.txt",),
        None,
    )
    assert r.kind == "teacher" and r.path == directory
    assert [x.id for x in store.verify(bad.id[:5])] == [bad.id]


def test_verify_reports_an_unreadable_manifest(store: ArtifactStore) -> None:
    m = _build(store)
    manifest_file = store.path(m) / "manifest.json"
    manifest_file.write_text('{"schema": "eaa.manifest/1", ')
    (r,) = store.verify()
    assert not r.ok and str(manifest_file) in r.error and "not valid JSON" in r.error
    with pytest.raises(CorruptArtifactError) as info:
        store.resolve(m.id)
    assert str(info.value) == (
        f"artefact {m.id}: cannot read {manifest_file} (not valid JSON: Expecting property name "
        f"enclosed in double quotes at line 1 column 30); {_fix(m.id)}"
    )
    assert store.list() == []


def test_file_refuses_a_tampered_payload(store: ArtifactStore) -> None:
    m = _build(store, kind="tree", stage="distill", files={"tree.pkl": b"\x80\x04K\x01."})
    loads = []

    def load_tree(path: Path) -> bytes:  # stands in for pickle.load
        loads.append(path)
        return path.read_bytes()

    assert load_tree(store.file(m, "tree.pkl")) == b"\x80\x04K\x01."
    path = store.path(m) / "tree.pkl"
    path.write_bytes(b"\x80\x04K\x02.")
    with pytest.raises(CorruptArtifactError) as info:
        load_tree(store.file(m, "tree.pkl"))
    assert str(info.value) == (
        f"artefact {m.id}: tree.pkl does not match its manifest sha256 (the file was changed or "
        f"damaged); {_fix(m.id)}"
    )
    assert len(loads) == 1
    assert store.file(m, "tree.pkl", verify=False) == path

    path.unlink()
    with pytest.raises(CorruptArtifactError) as info:
        store.file(m.id, "tree.pkl")
    assert str(info.value) == (
        f"artefact {m.id}: tree.pkl is missing (the file was deleted); {_fix(m.id)}"
    )
    with pytest.raises(CorruptArtifactError, match="has no file 'model.pt' in its manifest"):
        store.file(m, "model.pt")


def test_file_sha256_matches_hashlib(tmp_path: Path) -> None:
    path = tmp_path / "big.bin"
    data = bytes(range(256)) * 9000  # > one 1 MiB chunk
    path.write_bytes(data)
    assert file_sha256(path) == hashlib.sha256(data).hexdigest()


# --- resolving and names --------------------------------------------------------------------------


def _colliding_configs() -> tuple[dict, dict]:
    """Two teacher configs whose ids share their first 4 hex characters (found by search)."""
    seen: dict[str, dict] = {}
    for i in range(100_000):
        config = {"seed": 0, "i": i}
        prefix = artifact_id("train-teacher", config, [], eaa_cli.__version__)[:4]
        if prefix in seen:
            return seen[prefix], config
        seen[prefix] = config
    raise AssertionError("no 4-hex prefix collision found")


def test_resolve_by_id_prefix_and_alias(store: ArtifactStore) -> None:
    teacher = _build(store)
    tree = _build(store, kind="tree", stage="distill", inputs=(teacher.id,))
    store.set_name("fig3-teacher", teacher.id)

    assert (
        store.resolve(teacher.id) == store.resolve(teacher.id[:4]) == store.resolve("fig3-teacher")
    )
    assert store.resolve("fig3-teacher").names == ("fig3-teacher",)
    assert store.resolve(tree.id[:7], kind="tree").id == tree.id
    assert store.resolve(tree.id).names == ()


def test_resolve_errors_have_exact_messages(store: ArtifactStore) -> None:
    first_config, second_config = _colliding_configs()
    a = _build(store, config=first_config)
    b = _build(store, kind="tree", stage="train-teacher", config=second_config)
    assert a.id[:4] == b.id[:4] and a.id != b.id
    root = str(store.root)

    with pytest.raises(ArtifactNotFoundError) as info:
        store.resolve(a.id[:4])
    first, second = sorted([(a.id, "teacher"), (b.id, "tree")])
    assert str(info.value) == (
        f"artefact prefix '{a.id[:4]}' is ambiguous in {root}: {first[0]} ({first[1]}), "
        f"{second[0]} ({second[1]}); pass more characters"
    )
    with pytest.raises(ArtifactNotFoundError) as info:
        store.resolve("abc")
    assert str(info.value) == f"no artefact 'abc' in {root}; list them with `eaa artifacts list`"
    with pytest.raises(ArtifactNotFoundError) as info:
        store.resolve("ffffffffffff")
    assert str(info.value) == (
        f"no artefact 'ffffffffffff' in {root}; list them with `eaa artifacts list`"
    )
    with pytest.raises(WrongArtifactKindError) as info:
        store.resolve(b.id, kind="teacher")
    assert str(info.value) == (
        f"artefact {b.id} is a tree, not a teacher; pass a teacher id "
        "(list them with `eaa artifacts list --kind teacher`)"
    )


def test_default_root_appears_as_typed_in_messages(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ArtifactNotFoundError) as info:
        ArtifactStore().resolve("abc")
    assert str(info.value) == (
        "no artefact 'abc' in ./artifacts; list them with `eaa artifacts list`"
    )
    assert not (tmp_path / "artifacts").exists()  # reading never creates the root


@pytest.mark.parametrize("bad", ["", ".hidden", "a/b", "has space", "3f9c2a1b7d04", "x" * 101])
def test_set_name_rejects_bad_names(store: ArtifactStore, bad: str) -> None:
    m = _build(store)
    with pytest.raises(ConfigError) as info:
        store.set_name(bad, m.id)
    assert str(info.value) == (
        "an artefact name must be 1-100 characters from A-Z a-z 0-9 . _ -, not start with '.', "
        f"and not be 12 lowercase hex characters (an id); got {bad!r}."
    )
    assert store.names() == {}


def test_set_name_repoints_and_lists(store: ArtifactStore) -> None:
    old = _build(store, config={"seed": 0})
    new = _build(store, config={"seed": 1})
    store.set_name("best", old.id)
    store.set_name("v1.0_final-B", old.id[:5])
    assert store.names() == {"best": old.id, "v1.0_final-B": old.id}
    store.set_name("best", new.id)
    assert store.names() == {"best": new.id, "v1.0_final-B": old.id}
    assert (store.root / ".names" / "best").read_text() == new.id + "\n"
    assert [p.name for p in (store.root / ".names").iterdir() if p.name.startswith(".")] == []
    with pytest.raises(ArtifactNotFoundError):
        store.set_name("ghost", "ffffffffffff")
    listed = {m.id: m.names for m in store.list()}
    assert listed == {old.id: ("v1.0_final-B",), new.id: ("best",)}


def test_list_sorts_and_filters(store: ArtifactStore, monkeypatch) -> None:
    made = {}
    for kind, stamp, seed in [
        ("tree", "2026-01-02T00:00:00Z", 0),
        ("teacher", "2026-01-03T00:00:00Z", 1),
        ("teacher", "2026-01-01T00:00:00Z", 2),
    ]:
        monkeypatch.setattr(store_artifacts, "utc_now", lambda stamp=stamp: stamp)
        made[seed] = _build(store, kind=kind, stage=kind, config={"seed": seed}).id
    assert [m.id for m in store.list()] == [made[2], made[1], made[0]]
    assert [m.id for m in store.list(kind="teacher")] == [made[2], made[1]]
    assert store.list(kind="figure") == []


# --- lineage and gc -------------------------------------------------------------------------------


def _chain(store: ArtifactStore) -> tuple[Manifest, Manifest, Manifest]:
    teacher = _build(store)
    tree = _build(store, kind="tree", stage="distill", inputs=(teacher.id,))
    run = _build(store, kind="run", stage="advise", inputs=(teacher.id, tree.id))
    return teacher, tree, run


def test_lineage_of_a_three_level_chain(store: ArtifactStore) -> None:
    teacher, tree, run = _chain(store)
    store.set_name("fig3-run", run.id)

    node = store.lineage("fig3-run")
    assert (node.id, node.kind, node.stage, node.names, node.status) == (
        run.id,
        "run",
        "advise",
        ("fig3-run",),
        "ok",
    )
    assert [(c.id, c.kind) for c in node.children] == [(teacher.id, "teacher"), (tree.id, "tree")]
    assert node.children[0].children == ()
    (grandchild,) = node.children[1].children
    assert (grandchild.id, grandchild.stage, grandchild.status) == (
        teacher.id,
        "train-teacher",
        "ok",
    )

    # a deleted input shows up as missing, not as an exception
    import shutil

    shutil.rmtree(store.path(teacher))
    node = store.lineage(run.id)
    assert [(c.id, c.status, c.kind) for c in node.children] == [
        (teacher.id, "missing", None),
        (tree.id, "ok", "tree"),
    ]
    assert node.children[1].children[0].status == "missing"


def test_gc_unnamed_keeps_named_chains(store: ArtifactStore) -> None:
    teacher, tree, run = _chain(store)
    orphan = _build(store, config={"seed": 99}, files={"model.pt": b"12345"})
    store.set_name("fig3-run", run.id)
    store.set_name("gone", orphan.id)
    (store.root / "README.md").write_text("# my artefacts\n")

    plain = store.gc()
    assert plain.artifacts == () and orphan.id in {m.id for m in store.list()}

    import shutil

    shutil.rmtree(store.path(orphan))  # the alias "gone" now dangles
    orphan2 = _build(store, config={"seed": 98}, files={"model.pt": b"12345"})

    preview = store.gc(dry_run=True, unnamed=True)
    assert preview.artifacts == (orphan2.id,) and preview.aliases == ("gone",)
    assert store.exists(orphan2.id) and "gone" in store.names()

    orphan_bytes = sum(f.stat().st_size for f in store.path(orphan2).rglob("*") if f.is_file())
    report = store.gc(unnamed=True)
    assert report.artifacts == (orphan2.id,)
    assert report.aliases == ("gone",)
    assert report.bytes_freed == orphan_bytes
    assert {m.id for m in store.list()} == {teacher.id, tree.id, run.id}
    assert store.names() == {"fig3-run": run.id}
    assert all(r.ok for r in store.verify())
    assert (store.root / "README.md").read_text() == "# my artefacts\n"
    assert list((store.root / ".tmp").iterdir()) == []


def test_gc_unnamed_refuses_when_a_kept_manifest_is_unreadable(store: ArtifactStore) -> None:
    teacher, tree, run = _chain(store)
    store.set_name("fig3-run", run.id)
    (store.path(tree) / "manifest.json").write_text("not json")
    with pytest.raises(CorruptArtifactError, match=f"artefact {tree.id}: cannot read"):
        store.gc(unnamed=True)
    assert store.exists(teacher.id)


def test_gc_keeps_scratch_of_unfinished_builds_only(store: ArtifactStore) -> None:
    done = _build(store)
    unfinished_id = artifact_id("distill", {"seed": 5}, [], eaa_cli.__version__)
    for artefact in (done.id, unfinished_id):
        (store.root / ".scratch" / artefact).mkdir(parents=True)
        (store.root / ".scratch" / artefact / "ckpt.bin").write_bytes(b"1234")
    report = store.gc()
    assert report.scratch == (done.id,)
    assert report.bytes_freed == 4
    assert not (store.root / ".scratch" / done.id).exists()
    assert (store.root / ".scratch" / unfinished_id / "ckpt.bin").read_bytes() == b"1234"


# --- manifests that were edited, damaged or signed under another key ----------------------------


def _rewrite(store: ArtifactStore, m: Manifest, *, key: str | None = None, **changes) -> Path:
    """Edit fields of ``m``'s manifest and recompute its digest as a forger would."""
    edited = dataclasses.replace(m, **changes)
    edited = dataclasses.replace(edited, digest=edited.expected_digest(key and key.encode()))
    path = store.path(m) / "manifest.json"
    path.write_text(edited.to_json() + "\n")
    return path


def test_every_byte_flip_in_a_manifest_is_refused(store: ArtifactStore) -> None:
    m = _build(store, metrics={"final_return": 9.75, "nodes": 27})
    path = store.path(m) / "manifest.json"
    good = path.read_bytes()
    rng = np.random.default_rng(0)
    for pos in rng.choice(len(good) - 1, size=40, replace=False):  # not the final newline
        bad = bytearray(good)
        bad[pos] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(bad))
        (result,) = store.verify(m.id)
        assert not result.ok, f"a flip at byte {pos} passed: {bytes(bad)[pos - 20 : pos + 20]}"
        with pytest.raises(CorruptArtifactError, match=_fix(m.id).replace("`", ".")):
            store.resolve(m.id)
    path.write_bytes(good)
    assert store.verify(m.id)[0].ok


@pytest.mark.parametrize(
    "change",
    [{"config": {"seed": 1, "lr": 0.1}}, {"inputs": ["a1b2c3d4e5f6"]}, {"stage": "distill"}],
)
def test_an_edited_lineage_is_refused_even_with_a_fresh_digest(store, change) -> None:
    m = _build(store)
    _rewrite(store, m, **change)
    (result,) = store.verify(m.id)
    assert "its id does not match its stage, config, inputs and code version" in result.error
    with pytest.raises(CorruptArtifactError, match="it was edited"):
        store.resolve(m.id)


def test_a_signing_key_refuses_manifests_it_did_not_sign(tmp_path: Path) -> None:
    root = tmp_path / "shared"
    signed = ArtifactStore(root, key="lab-secret")
    m = _build(signed, metrics={"final_return": 9.75})
    assert set(m.digest) == {"sha256", "hmac_sha256"}
    assert signed.resolve(m.id) == m
    assert ArtifactStore(root).resolve(m.id) == m  # without a key: the plain digest is checked
    other = ArtifactStore(root, key="someone-else")
    with pytest.raises(CorruptArtifactError, match="signed under another key than this store's"):
        other.resolve(m.id)
    # an edit with a consistent plain digest passes a keyless store, never a keyed one
    _rewrite(signed, m, metrics={"final_return": 10.0})
    assert ArtifactStore(root).resolve(m.id).metrics == {"final_return": 10.0}
    with pytest.raises(CorruptArtifactError, match=r"not signed, and this store has a signing key"):
        signed.resolve(m.id)
    _rewrite(signed, m, key="someone-else", metrics={"final_return": 10.0})
    with pytest.raises(CorruptArtifactError, match="signed under another key"):
        signed.resolve(m.id)


def test_the_key_comes_from_the_environment(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("EAA_STORE_KEY", "from-env")
    m = _build(ArtifactStore(tmp_path / "s"))
    monkeypatch.delenv("EAA_STORE_KEY")
    assert m.digest["hmac_sha256"] == m.expected_digest(b"from-env")["hmac_sha256"]
    with pytest.raises(CorruptArtifactError, match="signed under another key"):
        ArtifactStore(tmp_path / "s", key="other").resolve(m.id)


def test_manifests_of_older_stores_stay_readable_without_a_key(store: ArtifactStore) -> None:
    m = _build(store)
    path = store.path(m) / "manifest.json"
    doc = json.loads(path.read_text())
    del doc["digest"]
    path.write_text(canonical_json({**doc, "schema": "eaa.manifest/1"}) + "\n")
    old = store.resolve(m.id)
    assert old.schema == "eaa.manifest/1" and old.digest is None
    assert store.verify(m.id)[0].ok
    with pytest.raises(CorruptArtifactError, match="not signed, and this store has a signing key"):
        ArtifactStore(store.root, key="k").resolve(m.id)


def test_manifests_written_before_cpu_time_was_recorded_still_verify(store: ArtifactStore) -> None:
    m = _build(store)
    path = store.path(m) / "manifest.json"
    doc = json.loads(path.read_text())
    assert isinstance(doc["cpu_time_s"], float)
    del doc["cpu_time_s"], doc["digest"]  # what the store wrote before the field existed
    doc["digest"] = {"sha256": hashlib.sha256(canonical_json(doc).encode()).hexdigest()}
    path.write_text(canonical_json(doc) + "\n")
    old = store.resolve(m.id)
    assert old.cpu_time_s is None and old.wall_time_s == m.wall_time_s
    assert old.to_json() + "\n" == path.read_text()  # not written back with a None field
    assert store.verify(m.id)[0].ok


@pytest.mark.parametrize("bad", ["3.5", True, [1.0], float("inf")])
def test_a_cpu_time_that_is_not_a_number_is_refused(store: ArtifactStore, bad) -> None:
    m = _build(store)
    doc = json.loads(m.to_json())
    doc["cpu_time_s"] = bad
    with pytest.raises(ValueError, match="field 'cpu_time_s' has an invalid value"):
        Manifest.from_json(json.dumps(doc))


# --- stale code and CPU kernels ------------------------------------------------------------------


def test_manifest_records_the_stage_source_and_the_cpu_kernels(store: ArtifactStore) -> None:
    m = _build(store)
    assert m.code["source_sha256"] == stage_source_digest("train-teacher")
    assert len(m.code["source_sha256"]) == 64
    assert m.libraries["cpu_kernels"] == current_cpu_kernels()
    assert not is_stale(m)
    (result,) = store.verify(m.id)
    assert result.ok and result.stale is False and result.kernels is None


def test_an_artefact_built_by_other_code_is_stale_and_its_reuse_warns(
    store: ArtifactStore, monkeypatch, caplog
) -> None:
    m = _build(store)
    monkeypatch.setattr(store_manifest, "stage_source_digest", lambda stage: "0" * 64)
    assert is_stale(m)
    (result,) = store.verify(m.id)
    assert result.ok and result.stale is True  # stale is not damage
    with caplog.at_level("WARNING"):
        again = _build(store)
    assert again.id == m.id
    (warning,) = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert f"reusing teacher {m.id}, built by other code" in warning
    assert "--force" in warning and "eaa artifacts verify --stale" in warning


def test_other_cpu_kernels_are_noted_by_verify(store: ArtifactStore) -> None:
    m = _build(store)
    path = store.path(m) / "manifest.json"
    libraries = {**m.libraries, "cpu_kernels": "aarch64; torch DEFAULT; MKL_CBWR auto; numpy ASIMD"}
    edited = dataclasses.replace(m, libraries=libraries)
    edited = dataclasses.replace(edited, digest=edited.expected_digest())
    path.write_text(edited.to_json() + "\n")
    (result,) = store.verify(m.id)
    assert result.ok and result.kernels == libraries["cpu_kernels"]


def test_stage_source_digest_ignores_comments_and_blank_lines_but_not_code(tmp_path) -> None:
    base = "import os\n\n\ndef f():\n    return 1\n"
    commented = "# a comment\nimport os\n\ndef f():   \n    # why\n    return 1\n"
    changed = "import os\n\ndef f():\n    return 2\n"
    assert sources.code_lines(base) == sources.code_lines(commented)
    assert sources.code_lines(base) != sources.code_lines(changed)


def test_stage_closure_follows_imports_and_registry_entry_points() -> None:
    closure = sources.module_closure("eaa_cli.stages.train_teacher")
    assert "eaa_cli.learners.coma" in closure  # imported
    assert "eaa_cli.envs.usar" in closure  # loaded through the env registry's entry point
    assert "eaa_cli.cli" not in closure  # the CLI is above the stages
    assert sources.stage_module("train-ltt") == "eaa_cli.stages.train_ltt"
    assert sources.stage_module("no-such-stage") is None


def test_verify_stale_lists_only_artefacts_built_by_other_code(
    store: ArtifactStore, monkeypatch
) -> None:
    from typer.testing import CliRunner

    from eaa_cli.cli import app

    current = _build(store)
    old = _build(store, config={"seed": 1, "lr": 0.1})
    path = store.path(old) / "manifest.json"
    edited = dataclasses.replace(old, code={**old.code, "source_sha256": "0" * 64})
    path.write_text(dataclasses.replace(edited, digest=edited.expected_digest()).to_json() + "\n")

    def verify(*args: str):
        return CliRunner().invoke(app, ["--store", str(store.root), "artifacts", "verify", *args])

    listed = verify("--stale")
    assert listed.exit_code == 1
    assert old.id in listed.output and current.id not in listed.output
    assert "1 stale" in listed.output
    everything = verify()
    assert everything.exit_code == 0  # stale is a note, not damage
    assert "stale: built by other code" in everything.output
    assert verify("--stale", current.id).exit_code == 0
