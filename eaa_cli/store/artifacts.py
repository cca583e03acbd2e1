"""The artefact store itself: :class:`ArtifactStore` (build, resolve, verify, lineage, gc) and the
:class:`Build` a stage writes into.
"""

from __future__ import annotations

import builtins
import contextlib
import dataclasses
import fcntl
import hmac
import json
import logging
import os
import secrets
import shutil
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from eaa_cli.errors import (
    ArtifactNotFoundError,
    CorruptArtifactError,
    WrongArtifactKindError,
)
from eaa_cli.numerics import current_cpu_kernels
from eaa_cli.sources import stage_source_digest
from eaa_cli.store.files import (
    SEAL_SUFFIX,
    acquire_lock,
    fsync_dir,
    hash_and_sync,
    list_files,
    release_lock,
    remove_path,
    scratch_damage,
    tree_bytes,
    write_file_synced,
)
from eaa_cli.store.manifest import (
    DEFAULT_ROOT,
    HEX_RE,
    ID_RE,
    KEY_ENV,
    KIND_RE,
    MANIFEST_FILE,
    MANIFEST_SCHEMA,
    MIN_PREFIX,
    NAME_RE,
    GcReport,
    LineageNode,
    Manifest,
    VerifyResult,
    artifact_id,
    built_by,
    check_name,
    code_info,
    file_sha256,
    is_stale,
    library_versions,
    plain,
    utc_now,
)

__all__ = [
    "ArtifactStore",
    "Build",
]

logger = logging.getLogger(__name__)

_ALIAS_TMP_MAX_AGE_S = 60.0


# --- builds ---------------------------------------------------------------------------------------


class Build:
    """A build in progress, as yielded by :meth:`ArtifactStore.build`.

    If ``reused`` is True the artefact already existed: ``manifest`` is set and the caller skips its
    work. Otherwise the caller writes payload files under ``dir``, sets ``metrics`` (and optionally
    ``wall_time_s``), and the store commits them when the ``with`` block exits cleanly; ``manifest``
    is set after that.
    """

    def __init__(
        self,
        *,
        store: ArtifactStore,
        id: str,
        kind: str,
        stage: str,
        config: dict[str, Any],
        inputs: list[str],
        seed: int | None,
        command: list[str],
        tmp_dir: Path | None,
        manifest: Manifest | None,
    ) -> None:
        self.id = id
        self.kind = kind
        self.stage = stage
        self.config = config
        self.inputs = inputs
        self.seed = seed
        self.command = command
        self.reused = manifest is not None
        self.manifest: Manifest | None = manifest
        self.metrics: dict[str, Any] = dict(manifest.metrics) if manifest is not None else {}
        self.wall_time_s: float | None = None
        self._store = store
        self._tmp_dir = tmp_dir

    @property
    def dir(self) -> Path:
        """The temp directory to write payload files into (not available on a reused build)."""
        if self._tmp_dir is None:
            raise RuntimeError(
                f"build {self.id} reused a finished artefact; there is nothing to write"
            )
        return self._tmp_dir

    @property
    def scratch(self) -> Path:
        """``<root>/.scratch/<id>/``, created on first use: checkpoints that survive a crash.

        It is kept when the build fails (a rerun computes the same id and finds it again) and
        deleted when the build commits.
        """
        if self._tmp_dir is None:
            raise RuntimeError(f"build {self.id} reused a finished artefact; it has no scratch dir")
        path = self._store._scratch_dir(self.id)
        path.mkdir(parents=True, exist_ok=True)
        return path

    def seal(self, path: Path) -> None:
        """Record the sha256 of the scratch file ``path`` beside it (``<name>.sha256``).

        Call it after each checkpoint write; :meth:`scratch_damage` (on resume) and
        :meth:`ArtifactStore.gc` then tell a damaged checkpoint from a good one.
        """
        write_file_synced(path.with_name(path.name + SEAL_SUFFIX), file_sha256(path) + "\n")

    def scratch_damage(self) -> list[str]:
        """The scratch files that differ from their seal, or whose sealed file is gone."""
        return scratch_damage(self._store._scratch_dir(self.id))

    def clear_scratch(self) -> None:
        """Empty the scratch dir (a damaged checkpoint: the build starts over)."""
        path = self._store._scratch_dir(self.id)
        shutil.rmtree(path, ignore_errors=True)
        path.mkdir(parents=True, exist_ok=True)

    def __repr__(self) -> str:
        return (
            f"Build(id={self.id!r}, kind={self.kind!r}, stage={self.stage!r}, reused={self.reused})"
        )


# --- the store ------------------------------------------------------------------------------------


class ArtifactStore:
    """An on-disk, content-addressed artefact store rooted at ``root`` (no server, no database).

    Construction only stores the path; directories are created by the first build.

    Examples
    --------
    >>> import tempfile
    >>> store = ArtifactStore(tempfile.mkdtemp())
    >>> with store.build(kind="figure", stage="plot", config={"figure": "fig3"}, inputs=[],
    ...                  seed=None, command=["eaa", "plot", "fig3"]) as b:
    ...     if not b.reused:
    ...         _ = (b.dir / "data.csv").write_text("x,y\\n0,1\\n")
    ...         b.metrics = {"n_points": 1}
    >>> store.resolve(b.id, kind="figure").outputs["data.csv"]["bytes"]
    8
    """

    def __init__(
        self, root: str | os.PathLike[str] = DEFAULT_ROOT, *, key: str | bytes | None = None
    ) -> None:
        self._root_text = os.fspath(root)
        self.root = Path(root)
        """the store's root directory"""
        if key is None:
            key = os.environ.get(KEY_ENV) or None
        self._key: bytes | None = key.encode("utf-8") if isinstance(key, str) else key

    def __repr__(self) -> str:
        return f"ArtifactStore({self._root_text!r})"

    # --- paths

    def _show(self, *parts: str) -> str:
        """A path under the root as the user spelled the root (for messages)."""
        return os.path.join(self._root_text, *parts)

    @property
    def _tmp(self) -> Path:
        return self.root / ".tmp"

    @property
    def _locks(self) -> Path:
        return self.root / ".locks"

    @property
    def _names_dir(self) -> Path:
        return self.root / ".names"

    def _scratch_dir(self, artifact_id: str) -> Path:
        return self.root / ".scratch" / artifact_id

    def _lock_path(self, artifact_id: str) -> Path:
        return self._locks / f"{artifact_id}.lock"

    def _kinds(self) -> list[str]:
        """Kind directories under the root, sorted (hidden entries and files excluded)."""
        try:
            entries = sorted(os.scandir(self.root), key=lambda e: e.name)
        except (FileNotFoundError, NotADirectoryError):
            return []
        return [e.name for e in entries if e.is_dir() and KIND_RE.fullmatch(e.name)]

    def _scan(self) -> list[tuple[str, str]]:
        """Every finished artefact as (kind, id), sorted."""
        found = []
        for kind in self._kinds():
            try:
                entries = os.scandir(self.root / kind)
            except OSError:
                continue
            with entries:
                found += [(kind, e.name) for e in entries if e.is_dir() and ID_RE.fullmatch(e.name)]
        return sorted(found)

    def _find(self, artifact_id: str) -> tuple[str, Path] | None:
        """(kind, directory) of the finished artefact ``artifact_id`` (a full id), if any."""
        if not ID_RE.fullmatch(artifact_id):
            return None
        for kind in self._kinds():
            path = self.root / kind / artifact_id
            if path.is_dir():
                return kind, path
        return None

    # --- reading

    def _read_alias(self, name: str) -> str | None:
        try:
            text = (self._names_dir / name).read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError):
            return None
        return text if ID_RE.fullmatch(text) else None

    def names(self) -> dict[str, str]:
        """Every alias and the id it points at, sorted by name (dangling aliases included)."""
        try:
            entries = sorted(e.name for e in os.scandir(self._names_dir) if e.is_file())
        except (FileNotFoundError, NotADirectoryError):
            return {}
        out = {}
        for name in entries:
            if name.startswith("."):
                continue  # an alias being written (see set_name)
            target = self._read_alias(name)
            if target is not None:
                out[name] = target
        return out

    def _names_by_id(self) -> dict[str, tuple[str, ...]]:
        by_id: dict[str, list[str]] = {}
        for name, target in self.names().items():
            by_id.setdefault(target, []).append(name)
        return {k: tuple(sorted(v)) for k, v in by_id.items()}

    def _corrupt(self, artifact_id: str, kind: str, reason: str) -> CorruptArtifactError:
        where = self._show(kind, artifact_id, MANIFEST_FILE)
        return CorruptArtifactError(
            f"artefact {artifact_id}: cannot read {where} ({reason}); run "
            f"`eaa artifacts verify {artifact_id}` and rebuild it with --force"
        )

    def _load(self, kind: str, artifact_id: str) -> Manifest:
        """Read and check the manifest of the artefact at ``<root>/<kind>/<id>/``."""
        path = self.root / kind / artifact_id / MANIFEST_FILE
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise self._corrupt(artifact_id, kind, "the file is missing") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise self._corrupt(artifact_id, kind, f"unreadable: {exc}") from None
        try:
            manifest = Manifest.from_json(text)
        except json.JSONDecodeError as exc:
            reason = f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
            raise self._corrupt(artifact_id, kind, reason) from None
        except (ValueError, TypeError) as exc:
            raise self._corrupt(artifact_id, kind, f"not an eaa manifest: {exc}") from None
        if manifest.id != artifact_id or manifest.kind != kind:
            reason = f"it describes {manifest.kind} {manifest.id}, not {kind} {artifact_id}"
            raise self._corrupt(artifact_id, kind, reason)
        distrust = self._distrust(manifest)
        if distrust is not None:
            raise self._corrupt(artifact_id, kind, distrust)
        return manifest

    def _distrust(self, manifest: Manifest) -> str | None:
        """Why ``manifest`` must not be trusted (None: it is what its store wrote)."""
        if manifest.expected_id() != manifest.id:
            return "its id does not match its stage, config, inputs and code version: it was edited"
        if manifest.digest is None:  # an eaa.manifest/1 manifest, written before digests
            if self._key is not None:
                return f"it is not signed, and this store has a signing key ({KEY_ENV})"
            return None
        expected = manifest.expected_digest(self._key)
        if not hmac.compare_digest(manifest.digest["sha256"], expected["sha256"]):
            return "its digest does not match its content: it was edited or damaged"
        if self._key is not None:
            signature = manifest.digest.get("hmac_sha256")
            if signature is None:
                return f"it is not signed, and this store has a signing key ({KEY_ENV})"
            if not hmac.compare_digest(signature, expected["hmac_sha256"]):
                return f"it was signed under another key than this store's ({KEY_ENV})"
        return None

    def _with_names(self, manifest: Manifest, by_id: Mapping[str, tuple[str, ...]]) -> Manifest:
        return dataclasses.replace(manifest, names=by_id.get(manifest.id, ()))

    def _not_found(self, ref: str) -> ArtifactNotFoundError:
        return ArtifactNotFoundError(
            f"no artefact {ref!r} in {self._root_text}; list them with `eaa artifacts list`"
        )

    def _locate(self, ref: str) -> tuple[str, str]:
        """(kind, id) named by ``ref`` without reading its manifest.

        Precedence: a full id, then an alias, then a unique id prefix of >= 4 hex characters.
        """
        if not isinstance(ref, str) or not ref:
            raise self._not_found(str(ref))
        found = self._find(ref)
        if found is not None:
            return found[0], ref
        if NAME_RE.fullmatch(ref) and (self._names_dir / ref).is_file():
            target = self._read_alias(ref)
            found = self._find(target) if target is not None else None
            if found is None or target is None:
                raise ArtifactNotFoundError(
                    f"alias {ref!r} points at {target or 'an unreadable id'}, which is not in "
                    f"{self._root_text}; re-point it with `eaa artifacts name` or remove it with "
                    "`eaa artifacts gc`"
                )
            return found[0], target
        if len(ref) >= MIN_PREFIX and HEX_RE.fullmatch(ref):
            matches = [(kind, i) for kind, i in self._scan() if i.startswith(ref)]
            if len(matches) == 1:
                return matches[0]
            if len(matches) > 1:
                listed = ", ".join(
                    f"{i} ({kind})" for kind, i in sorted(matches, key=lambda m: m[1])
                )
                raise ArtifactNotFoundError(
                    f"artefact prefix {ref!r} is ambiguous in {self._root_text}: {listed}; "
                    "pass more characters"
                )
        raise self._not_found(ref)

    def resolve(self, ref: str, kind: str | None = None) -> Manifest:
        """The manifest named by ``ref``: a full id, an alias, or a unique id prefix (>= 4 chars).

        Parameters
        ----------
        kind : if given, the artefact must be of this kind (``"teacher"``, ``"tree"``, ...).

        Raises
        ------
        ArtifactNotFoundError
            Nothing matches, the prefix is ambiguous (the message lists the candidates), or an alias
            points at a missing artefact.
        WrongArtifactKindError
            The artefact exists but is of another kind.
        CorruptArtifactError
            Its ``manifest.json`` is missing, not valid JSON, or not an eaa manifest.
        """
        found_kind, found_id = self._locate(ref)
        if kind is not None and found_kind != kind:
            raise WrongArtifactKindError(
                f"artefact {found_id} is a {found_kind}, not a {kind}; pass a {kind} id "
                f"(list them with `eaa artifacts list --kind {kind}`)"
            )
        return self._with_names(self._load(found_kind, found_id), self._names_by_id())

    def exists(self, artifact_id: str) -> bool:
        """True if a finished artefact with this full id is in the store."""
        return self._find(artifact_id) is not None

    def path(self, manifest_or_id: Manifest | str) -> Path:
        """The directory of a finished artefact (its manifest, or any ref :meth:`resolve` takes)."""
        if isinstance(manifest_or_id, Manifest):
            return self.root / manifest_or_id.kind / manifest_or_id.id
        kind, found_id = self._locate(manifest_or_id)
        return self.root / kind / found_id

    def file(self, manifest: Manifest | str, relpath: str, *, verify: bool = True) -> Path:
        """The path of payload ``relpath`` of an artefact, after checking it against the manifest.

        Call this before unpickling or ``torch.load``-ing any payload: a file whose size or sha256
        differs from its manifest is never handed out (STYLE.md rule 16).

        Parameters
        ----------
        verify : re-hash the file (default); False only checks that it exists.

        Raises
        ------
        CorruptArtifactError
            The file is missing, was changed, or is not listed in the manifest.
        """
        if not isinstance(manifest, Manifest):
            manifest = self.resolve(manifest)
        fix = f"run `eaa artifacts verify {manifest.id}` and rebuild it with --force"
        entry = manifest.outputs.get(relpath)
        if entry is None:
            listed = ", ".join(manifest.outputs) or "none"
            raise CorruptArtifactError(
                f"artefact {manifest.id} ({manifest.kind}) has no file {relpath!r} in its manifest "
                f"(it has: {listed}); {fix}"
            )
        path = self.path(manifest) / relpath
        if not path.is_file():
            raise CorruptArtifactError(
                f"artefact {manifest.id}: {relpath} is missing (the file was deleted); {fix}"
            )
        if verify:
            same_size = path.stat().st_size == entry["bytes"]
            if not same_size or file_sha256(path) != entry["sha256"]:
                raise CorruptArtifactError(
                    f"artefact {manifest.id}: {relpath} does not match its manifest sha256 "
                    f"(the file was changed or damaged); {fix}"
                )
        return path

    def list(self, kind: str | None = None) -> list[Manifest]:
        """Every readable finished artefact (of ``kind`` if given), sorted by (kind, created, id).

        Unreadable manifests are skipped with a warning; :meth:`verify` reports them.
        """
        by_id = self._names_by_id()
        out = []
        for found_kind, found_id in self._scan():
            if kind is not None and found_kind != kind:
                continue
            try:
                out.append(self._with_names(self._load(found_kind, found_id), by_id))
            except CorruptArtifactError as exc:
                logger.warning("%s", exc)
        return sorted(out, key=lambda m: (m.kind, m.created_utc, m.id))

    # --- writing

    @contextlib.contextmanager
    def build(
        self,
        *,
        kind: str,
        stage: str,
        config: Mapping[str, Any],
        inputs: Sequence[str],
        seed: int | None,
        command: Sequence[str],
        force: bool = False,
        name: str | None = None,
    ) -> Iterator[Build]:
        """Build (or reuse) the artefact of ``stage`` on ``config`` and ``inputs``, atomically.

        The per-id lock is held for the whole ``with`` block, so a second process building the same
        id waits and then reuses the finished artefact. Payloads are written into a temp dir under
        ``<root>/.tmp/``; on a clean exit every file there is hashed, ``manifest.json`` is written
        and the dir is renamed to ``<root>/<kind>/<id>/``. On an exception the temp dir is deleted,
        nothing appears under ``<kind>/``, and the scratch dir is kept for a resumed build.

        Parameters
        ----------
        inputs : input artefacts (ids, unique prefixes or aliases), stored as full ids, in order.
        seed : the cell seed; when not None it must equal ``config["seed"]`` so that it enters the
            id.
        command : argv, recorded for information.
        force : rebuild even if the artefact exists; the old dir is removed only after the new one
            is in place (readers may briefly find neither while the two renames happen).
        name : the alias :meth:`finish` will point at it, checked here, before any work starts.

        Raises
        ------
        ArtifactNotFoundError, WrongArtifactKindError, CorruptArtifactError
            An input cannot be resolved or read, or the existing artefact cannot be read (rebuild it
            with ``force=True``).
        """
        if name is not None:
            check_name(name)
        if not isinstance(kind, str) or not KIND_RE.fullmatch(kind):
            raise ValueError(f"kind must match {KIND_RE.pattern}; got {kind!r}")
        if not isinstance(stage, str) or not stage:
            raise ValueError(f"stage must be a non-empty string; got {stage!r}")
        if isinstance(inputs, str):
            raise TypeError("inputs must be a sequence of artefact refs, not one string")
        if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
            raise TypeError(f"seed must be an int or None; got {seed!r}")
        plain_config = plain(dict(config))
        if seed is not None and plain_config.get("seed") != seed:
            raise ValueError(
                f"seed={seed} must also be config['seed'] (got {plain_config.get('seed')!r}) so "
                "that it enters the artefact id"
            )
        input_ids = [self._locate(ref)[1] for ref in inputs]
        for ref in input_ids:  # an unreadable input must not silently feed a new artefact
            found = self._find(ref)
            if found is None:  # removed (gc) since it was resolved a moment ago
                raise self._not_found(ref)
            self._load(found[0], ref)
        from eaa_cli import __version__

        new_id = artifact_id(stage, plain_config, input_ids, __version__)
        command_list = [str(a) for a in command]

        logger.debug("build %s (%s %s): waiting for its lock", new_id, kind, stage)
        lock_fd = acquire_lock(self._lock_path(new_id), blocking=True)
        assert lock_fd is not None  # a blocking acquire waits for the lock
        try:
            existing = self._find(new_id)
            if existing is not None and not force:
                manifest = self._with_names(self._load(existing[0], new_id), self._names_by_id())
                if manifest.kind != kind:
                    raise WrongArtifactKindError(
                        f"artefact {new_id} is a {manifest.kind}, not a {kind}; pass a {kind} id "
                        f"(list them with `eaa artifacts list --kind {kind}`)"
                    )
                logger.info("reusing %s %s (%s)", kind, new_id, stage)
                if is_stale(manifest):
                    logger.warning(
                        "reusing %s %s, built by other code (%s); rebuild it with --force, or list "
                        "such artefacts with `eaa artifacts verify --stale`",
                        kind,
                        new_id,
                        built_by(manifest),
                    )
                yield Build(
                    store=self,
                    id=new_id,
                    kind=kind,
                    stage=stage,
                    config=plain_config,
                    inputs=input_ids,
                    seed=seed,
                    command=command_list,
                    tmp_dir=None,
                    manifest=manifest,
                )
                return

            self._tmp.mkdir(parents=True, exist_ok=True)
            tmp_dir = self._tmp / f"{new_id}.{os.getpid()}.{secrets.token_hex(4)}"
            tmp_dir.mkdir()
            build = Build(
                store=self,
                id=new_id,
                kind=kind,
                stage=stage,
                config=plain_config,
                inputs=input_ids,
                seed=seed,
                command=command_list,
                tmp_dir=tmp_dir,
                manifest=None,
            )
            started, cpu_started = time.perf_counter(), time.process_time()
            try:
                yield build
                wall_time_s = build.wall_time_s
                if wall_time_s is None:
                    wall_time_s = time.perf_counter() - started
                cpu_time_s = time.process_time() - cpu_started
                build.manifest = self._commit(
                    build, tmp_dir, existing, float(wall_time_s), cpu_time_s
                )
            except BaseException:
                shutil.rmtree(tmp_dir, ignore_errors=True)
                raise
            logger.info("built %s %s (%s) in %.1f s", kind, new_id, stage, wall_time_s)
        finally:
            release_lock(lock_fd)

    def _commit(
        self,
        build: Build,
        tmp_dir: Path,
        existing: tuple[str, Path] | None,
        wall_time_s: float,
        cpu_time_s: float,
    ) -> Manifest:
        """Hash the temp dir, write its manifest and rename it into place (the lock is held)."""
        if (tmp_dir / MANIFEST_FILE).exists():
            raise ValueError(
                f"{MANIFEST_FILE} is written by the store; do not create it in Build.dir"
            )
        outputs: dict[str, dict[str, Any]] = {}
        for relpath in list_files(tmp_dir):
            path = tmp_dir / relpath
            if path.is_symlink() or not path.is_file():
                raise ValueError(f"Build.dir may hold regular files only; {relpath} is not one")
            sha256, n_bytes = hash_and_sync(path)
            outputs[relpath] = {"sha256": sha256, "bytes": n_bytes}
        manifest = Manifest(
            schema=MANIFEST_SCHEMA,
            id=build.id,
            kind=build.kind,
            stage=build.stage,
            config=build.config,
            inputs=build.inputs,
            outputs=outputs,
            metrics=plain(dict(build.metrics)),
            seed=build.seed,
            code={**code_info(), "source_sha256": stage_source_digest(build.stage)},
            libraries={**library_versions(), "cpu_kernels": current_cpu_kernels()},
            command=build.command,
            created_utc=utc_now(),
            wall_time_s=wall_time_s,
            cpu_time_s=cpu_time_s,
        )
        manifest = dataclasses.replace(manifest, digest=manifest.expected_digest(self._key))
        text = manifest.to_json()
        write_file_synced(tmp_dir / MANIFEST_FILE, text + "\n")
        fsync_dir(tmp_dir)

        final = self.root / build.kind / build.id
        final.parent.mkdir(parents=True, exist_ok=True)
        aside = None
        if existing is not None:  # force: move the old artefact aside, remove it once replaced
            aside = self._tmp / f"{build.id}.old.{os.getpid()}.{secrets.token_hex(4)}"
            os.rename(existing[1], aside)
        try:
            os.rename(tmp_dir, final)
        except BaseException:
            if aside is not None and existing is not None:  # existing was moved aside
                os.rename(aside, existing[1])
            raise
        fsync_dir(final.parent)
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)
        shutil.rmtree(self._scratch_dir(build.id), ignore_errors=True)
        return self._with_names(Manifest.from_json(text), self._names_by_id())

    def finish(self, build: Build, name: str | None = None) -> Manifest:
        """The manifest of a finished (or reused) ``build``, after pointing ``name`` at it."""
        manifest = build.manifest
        assert manifest is not None, "finish() is called after the build's with-block"
        if name:
            self.set_name(name, manifest.id)
            manifest = self.resolve(manifest.id)
        return manifest

    def set_name(self, name: str, artifact_id: str) -> None:
        """Point the alias ``name`` at an artefact (any ref :meth:`resolve` takes); may re-point.

        Raises
        ------
        ConfigError
            ``name`` breaks the naming rule.
        ArtifactNotFoundError
            The target does not resolve.
        """
        check_name(name)
        _kind, target = self._locate(artifact_id)
        self._names_dir.mkdir(parents=True, exist_ok=True)
        tmp = self._names_dir / f".{name}.{os.getpid()}.{secrets.token_hex(4)}"
        try:
            write_file_synced(tmp, target + "\n")
            os.replace(tmp, self._names_dir / name)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            raise
        fsync_dir(self._names_dir)
        logger.info("name %s -> %s", name, target)

    # --- checking and maintenance

    def _verify_one(self, kind: str, found_id: str) -> VerifyResult:
        directory = self.root / kind / found_id
        try:
            manifest = self._load(kind, found_id)
        except CorruptArtifactError as exc:
            return VerifyResult(id=found_id, kind=kind, path=directory, error=str(exc))
        present = set(list_files(directory)) - {MANIFEST_FILE}
        missing, mismatched = [], []
        for relpath, entry in manifest.outputs.items():
            path = directory / relpath
            if not path.is_file():
                missing.append(relpath)
            elif path.stat().st_size != entry["bytes"] or file_sha256(path) != entry["sha256"]:
                mismatched.append(relpath)
        extra = sorted(present - set(manifest.outputs))
        built_with = manifest.libraries.get("cpu_kernels")
        return VerifyResult(
            id=found_id,
            kind=kind,
            path=directory,
            missing=tuple(missing),
            mismatched=tuple(mismatched),
            extra=tuple(extra),
            stale=is_stale(manifest) if "source_sha256" in manifest.code else None,
            kernels=str(built_with) if built_with not in (None, current_cpu_kernels()) else None,
        )

    def verify(self, ref: str | None = None) -> builtins.list[VerifyResult]:
        """Re-hash the outputs of one artefact (``ref``) or of all, against their manifests.

        A bad artefact is reported (missing, mismatched or extra files, an unreadable manifest),
        never raised.

        Raises
        ------
        ArtifactNotFoundError
            ``ref`` matches no artefact.
        """
        targets = [self._locate(ref)] if ref is not None else self._scan()
        return [self._verify_one(kind, found_id) for kind, found_id in targets]

    def lineage(self, ref: str) -> LineageNode:
        """The artefact ``ref`` and, recursively, its inputs; missing or unreadable ones marked."""
        kind, root_id = self._locate(ref)
        by_id = self._names_by_id()

        def node(node_id: str, path: tuple[str, ...]) -> LineageNode:
            names = by_id.get(node_id, ())
            found = self._find(node_id)
            if found is None:
                return LineageNode(node_id, None, None, names, "missing")
            try:
                manifest = self._load(found[0], node_id)
            except CorruptArtifactError:
                return LineageNode(node_id, found[0], None, names, "corrupt")
            # ids hash their inputs, so a cycle means a hand-edited manifest; cut it there
            children = tuple(
                node(i, (*path, node_id)) for i in manifest.inputs if i not in (*path, node_id)
            )
            return LineageNode(node_id, manifest.kind, manifest.stage, names, "ok", children)

        return node(root_id, ())

    def gc(self, *, dry_run: bool = False, unnamed: bool = False) -> GcReport:
        """Remove debris of crashed builds and, optionally, unreferenced artefacts.

        Always: leftover ``.tmp/`` builds (whose id lock is free), lock files no process holds,
        aliases whose target is gone, and scratch dirs of finished artefacts. With ``unnamed=True``
        also every artefact that is neither named nor (transitively) an input of a named one.
        ``README.md`` and anything else the store does not own are left alone; artefacts being
        built are skipped. Scratch dirs of builds that never finished are kept for their resume,
        unless a sealed checkpoint in them is damaged (:func:`scratch_damage`): those are removed.

        Raises
        ------
        CorruptArtifactError
            With ``unnamed=True``, a kept artefact's manifest cannot be read, so its inputs are
            unknown; nothing is removed.
        """
        removed_artifacts: list[str] = []
        removed_tmp: list[str] = []
        removed_locks: list[str] = []
        removed_aliases: list[str] = []
        removed_scratch: list[str] = []
        freed = 0
        pid_tag = f"{os.getpid()}.{secrets.token_hex(4)}"
        finished = {i: kind for kind, i in self._scan()}

        # --- unreferenced artefacts
        if unnamed:
            keep: set[str] = set()
            stack = [i for i in self.names().values() if i in finished]
            while stack:
                current = stack.pop()
                if current in keep or current not in finished:
                    continue
                keep.add(current)
                stack.extend(self._load(finished[current], current).inputs)
            for found_id, kind in sorted(finished.items()):
                if found_id in keep:
                    continue
                directory = self.root / kind / found_id
                size = tree_bytes(directory)
                if not dry_run:
                    fd = acquire_lock(self._lock_path(found_id), blocking=False)
                    if fd is None:
                        logger.info("gc: %s is being built; kept", found_id)
                        continue
                    try:
                        self._tmp.mkdir(parents=True, exist_ok=True)
                        doomed = self._tmp / f"{found_id}.gc.{pid_tag}"
                        os.rename(directory, doomed)  # disappears atomically, then is deleted
                        shutil.rmtree(doomed, ignore_errors=True)
                    finally:
                        release_lock(fd)
                removed_artifacts.append(found_id)
                freed += size

        # --- scratch dirs of finished (or just removed) artefacts
        scratch_root = self.root / ".scratch"
        for entry in sorted(scratch_root.iterdir()) if scratch_root.is_dir() else []:
            if entry.name not in finished and not scratch_damage(entry):
                continue  # a crashed build's intact checkpoints: kept for its resume
            freed_here = self._remove_if_unlocked(entry.name, entry, dry_run)
            if freed_here is not None:
                removed_scratch.append(entry.name)
                freed += freed_here

        # --- leftovers of crashed builds in .tmp (named "<id>.<...>")
        for entry in sorted(self._tmp.iterdir()) if self._tmp.is_dir() else []:
            entry_id = entry.name.split(".", 1)[0]
            if ID_RE.fullmatch(entry_id):
                freed_here = self._remove_if_unlocked(entry_id, entry, dry_run)
            else:
                freed_here = tree_bytes(entry)
                if not dry_run:
                    remove_path(entry)
            if freed_here is not None:
                removed_tmp.append(entry.name)
                freed += freed_here

        # --- aliases pointing at nothing (and alias temp files left by a crash)
        still_there = set(finished) - set(removed_artifacts)
        if self._names_dir.is_dir():
            now = time.time()
            for entry in sorted(self._names_dir.iterdir()):
                if entry.name.startswith("."):
                    with contextlib.suppress(OSError):
                        if now - entry.lstat().st_mtime > _ALIAS_TMP_MAX_AGE_S and not dry_run:
                            remove_path(entry)
                    continue
                if self._read_alias(entry.name) in still_there:
                    continue
                if not dry_run:
                    remove_path(entry)
                removed_aliases.append(entry.name)

        # --- lock files nobody holds
        for entry in sorted(self._locks.iterdir()) if self._locks.is_dir() else []:
            if entry.is_symlink() or not entry.is_file():
                continue
            if dry_run:
                if self._held(entry):
                    continue
            else:
                fd = acquire_lock(entry, blocking=False, create=False)
                if fd is None:
                    continue
                try:  # unlink while holding it; builders re-check the inode after locking
                    entry.unlink()
                except FileNotFoundError:
                    pass
                finally:
                    release_lock(fd)
            removed_locks.append(entry.name)

        report = GcReport(
            dry_run=dry_run,
            artifacts=tuple(removed_artifacts),
            tmp=tuple(removed_tmp),
            locks=tuple(removed_locks),
            aliases=tuple(removed_aliases),
            scratch=tuple(removed_scratch),
            bytes_freed=freed,
        )
        logger.info(
            "gc%s: %d entries, %d bytes", " (dry run)" if dry_run else "", report.n_removed, freed
        )
        return report

    def _held(self, lock: Path) -> bool:
        """True if some open file description holds the flock on ``lock`` (never creates it)."""
        try:
            fd = os.open(lock, os.O_RDWR)
        except FileNotFoundError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        finally:
            os.close(fd)
        return False

    def _remove_if_unlocked(self, artifact_id: str, entry: Path, dry_run: bool) -> int | None:
        """Remove ``entry`` unless a build of ``artifact_id`` holds its lock; its size, or None."""
        if dry_run:
            return None if self._held(self._lock_path(artifact_id)) else tree_bytes(entry)
        # holding the lock keeps a new build of this id from starting while we delete; a lock file
        # created here is removed by the stale-lock pass that follows
        fd = acquire_lock(self._lock_path(artifact_id), blocking=False)
        if fd is None:
            return None
        try:
            size = tree_bytes(entry)
            remove_path(entry)
            return size
        finally:
            release_lock(fd)
