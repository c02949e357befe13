"""The model store's manifest: loading, validation, its one default, ship, and the shipped store itself."""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import pytest

from grasp import manifest
from grasp.manifest import Entry, ManifestError, ShipRefused


def _entry(name: str = "multigrasp-v4", alias: str = "multi", **kw) -> Entry:
    version = name.rsplit("-v", 1)[1]
    fields = {"role": "grasp", "recipe": "recipes/multigrasp.yaml", "source_commit": "abc123", **kw}
    return Entry(name=name, alias=alias, file=f"{name}.onnx", version=version, **fields)


def _store(folder: Path, entries: list[Entry], default: str = "multi", **extra) -> Path:
    """A models folder with a file for each entry and a manifest of them."""
    folder.mkdir(parents=True, exist_ok=True)
    for e in entries:
        (folder / e.file).write_bytes(e.name.encode())
    data = manifest.Manifest(folder, tuple(entries), default).to_json() | extra
    (folder / manifest.MANIFEST_NAME).write_text(json.dumps(data))
    return folder


TWO = [_entry(), _entry("multigrasp-v8", "multi-avg")]


def test_load_reads_entries_paths_and_the_default(tmp_path):
    store = manifest.load(_store(tmp_path, TWO))
    assert [e.name for e in store.entries] == ["multigrasp-v4", "multigrasp-v8"]
    assert store.path("multi-avg") == tmp_path / "multigrasp-v8.onnx" == store.path(store.entry("multigrasp-v8"))
    assert store.default == "multi"
    assert manifest.load(_store(tmp_path, TWO, "multi-avg")).default == "multi-avg"
    with pytest.raises(KeyError, match="multi, multi-avg"):
        store.entry("single")


def test_a_missing_file_is_refused(tmp_path):
    _store(tmp_path, TWO)
    (tmp_path / "multigrasp-v8.onnx").unlink()
    with pytest.raises(ManifestError, match="names files that are not in .*: multigrasp-v8.onnx"):
        manifest.load(tmp_path)


def test_no_manifest_is_file_not_found(tmp_path):
    assert not manifest.has_manifest(tmp_path)
    with pytest.raises(FileNotFoundError, match="no model manifest"):
        manifest.load(tmp_path)


@pytest.mark.parametrize("entries, default, message", [
    ([_entry(), _entry("multigrasp-v8", "multi")], "multi", "duplicate alias 'multi'"),
    (TWO, "multi-fast", r"default 'multi-fast' is not an entry's alias \(aliases: multi, multi-avg\)"),
    (TWO, "", "no default: name the alias asked for when none is given"),
    (TWO, {"service": "multi"}, r"default \{'service': 'multi'\} is not an entry's alias"),
    ([replace(_entry(), file="multigrasp.onnx")], "multi", "not named by version"),
    ([replace(_entry(), version="5")], "multi", "does not end in its version '-v5'"),
])
def test_validation_errors_name_the_problem(tmp_path, entries, default, message):
    with pytest.raises(ManifestError, match=message):
        manifest.Manifest(tmp_path, tuple(entries), default)


def test_a_bad_file_is_a_manifest_error(tmp_path):
    (tmp_path / manifest.MANIFEST_NAME).write_text("{not json")
    with pytest.raises(ManifestError, match="is not JSON"):
        manifest.load(tmp_path)
    _store(tmp_path, TWO, format=3)
    with pytest.raises(ManifestError, match="format is not 2"):
        manifest.load(tmp_path)
    data = json.loads((tmp_path / manifest.MANIFEST_NAME).read_text()) | {"format": 2}
    del data["default"]
    (tmp_path / manifest.MANIFEST_NAME).write_text(json.dumps(data))
    with pytest.raises(ManifestError, match="no default"):
        manifest.load(tmp_path)
    data["default"] = "multi"
    data["models"][0]["colour"] = "red"
    (tmp_path / manifest.MANIFEST_NAME).write_text(json.dumps(data))
    with pytest.raises(ManifestError, match="colour"):
        manifest.load(tmp_path)


def test_a_format_1_manifest_is_refused_saying_what_changed(tmp_path):
    """Format 1 named a default per consumer; format 2 has one, and the old file is not guessed at."""
    _store(tmp_path, TWO)
    data = json.loads((tmp_path / manifest.MANIFEST_NAME).read_text())
    del data["default"]
    old = data | {"format": 1, "defaults": {"service": "multi", "robot": "multi-avg", "sim": "multi"}}
    (tmp_path / manifest.MANIFEST_NAME).write_text(json.dumps(old))
    with pytest.raises(ManifestError, match=r'format 1 \(a "defaults" alias per consumer\) is no longer read; '
                                            r'format 2 has one "default" alias'):
        manifest.load(tmp_path)


def test_default_alias_reads_the_folders_manifest_else_the_shipped_one(tmp_path):
    _store(tmp_path / "store", TWO, "multi-avg")
    assert manifest.default_alias(tmp_path / "store") == "multi-avg"
    assert manifest.default_alias(tmp_path) == manifest.default_alias() == manifest.load().default  # none there


def test_ship_copies_lists_and_refuses_to_replace(tmp_path):
    store = _store(tmp_path / "models", TWO)
    src = tmp_path / "runs" / "best.onnx"
    src.parent.mkdir()
    src.write_bytes(b"v3 single")
    single = _entry("singlegrasp-v3", "single")
    shipped = manifest.ship(store, single, src)
    assert shipped == store / "singlegrasp-v3.onnx" and shipped.read_bytes() == b"v3 single"
    assert oct(shipped.stat().st_mode & 0o777) == oct(manifest.FILE_MODE)
    assert manifest.load(store).entry("single") == single and manifest.load(store).default == "multi"  # kept
    with pytest.raises(ShipRefused, match="singlegrasp-v3.onnx is already shipped"):
        manifest.ship(store, single, src)
    src.write_bytes(b"v4 single")
    with pytest.raises(ShipRefused, match="would replace the shipped entry singlegrasp-v3"):
        manifest.ship(store, _entry("singlegrasp-v4", "single"), src)
    assert not (store / "singlegrasp-v4.onnx").exists()  # refused: nothing written
    assert [e.name for e in manifest.load(store).entries] == ["multigrasp-v4", "multigrasp-v8", "singlegrasp-v3"]


def test_ship_with_force_replaces_the_alias_and_keeps_the_old_checkpoint(tmp_path):
    old = _entry("multigrasp-v8", "multi-avg", checkpoint="checkpoints/multigrasp-v8.pt")
    store = _store(tmp_path / "models", [_entry(), old])
    (store / "checkpoints").mkdir()
    (store / old.checkpoint).write_bytes(b"v8 weights")
    src, ckpt = tmp_path / "v9.onnx", tmp_path / "v9.pt"
    src.write_bytes(b"v9")
    ckpt.write_bytes(b"v9 weights")
    new = _entry("multigrasp-v9", "multi-avg", checkpoint="checkpoints/multigrasp-v9.pt")
    manifest.ship(store, new, src, checkpoint_file=ckpt, force=True)
    after = manifest.load(store)
    assert after.path("multi-avg").read_bytes() == b"v9" and (store / new.checkpoint).read_bytes() == b"v9 weights"
    assert not (store / "multigrasp-v8.onnx").exists()  # the replaced file leaves the store (git keeps it)
    assert [(c.name, c.file) for c in after.checkpoints] == [("multigrasp-v8", "checkpoints/multigrasp-v8.pt")]
    assert sorted(p.name for p in store.glob("*.onnx")) == ["multigrasp-v4.onnx", "multigrasp-v9.onnx"]


def test_ship_with_a_default_makes_that_alias_the_stores_default(tmp_path):
    store = _store(tmp_path / "models", TWO)
    src = tmp_path / "best.onnx"
    src.write_bytes(b"v3 single")
    with pytest.raises(ManifestError, match="default 'multi-fast' is not an entry's alias"):
        manifest.ship(store, _entry("singlegrasp-v3", "single"), src, default="multi-fast")
    assert not (store / "singlegrasp-v3.onnx").exists()  # refused: nothing written
    manifest.ship(store, _entry("singlegrasp-v3", "single"), src, default="single")
    assert manifest.load(store).default == "single" == manifest.default_alias(store)


def test_ship_takes_a_mapping_and_starts_a_store(tmp_path):
    src = tmp_path / "m.onnx"
    src.write_bytes(b"m")
    fields = {"name": "multigrasp-v4", "role": "grasp", "alias": "multi", "version": "4",
              "recipe": "recipes/multigrasp.yaml", "source_commit": "abc123"}
    with pytest.raises(ManifestError, match="no default"):  # a new store needs its default
        manifest.ship(tmp_path / "new", fields, src)
    assert not (tmp_path / "new" / "multigrasp-v4.onnx").exists()
    manifest.ship(tmp_path / "new", fields, src, default="multi")
    new = manifest.load(tmp_path / "new")
    assert new.entry("multi").file == "multigrasp-v4.onnx" and new.default == "multi"
    with pytest.raises(ManifestError, match="not a manifest entry"):
        manifest.ship(tmp_path / "new", {**fields, "colour": "red"}, src)


def test_ship_writes_the_manifest_atomically(tmp_path, monkeypatch):
    store = _store(tmp_path / "models", TWO)
    before = (store / manifest.MANIFEST_NAME).read_text()
    src = tmp_path / "s.onnx"
    src.write_bytes(b"s")
    real_replace = os.replace

    def fail_on_manifest(a, b):
        if Path(b).name == manifest.MANIFEST_NAME:
            raise OSError("disk full")
        real_replace(a, b)

    monkeypatch.setattr(manifest.os, "replace", fail_on_manifest)
    with pytest.raises(OSError, match="disk full"):
        manifest.ship(store, _entry("singlegrasp-v3", "single"), src)
    assert (store / manifest.MANIFEST_NAME).read_text() == before  # the old manifest, whole
    assert not list(store.glob(".*.tmp"))  # no temporary file left behind


def test_writes_into_a_store_are_refused_outside_ship(tmp_path):
    store = _store(tmp_path / "models", TWO)
    for path in (store / "x.onnx", manifest.SHIPPED_MODELS_DIR / "x.onnx",
                 manifest.SHIPPED_MODELS_DIR / "checkpoints" / "x.pt"):
        with pytest.raises(ManifestError, match="is in the model store .*ship"):
            manifest.refuse_store_write(path)
    manifest.refuse_store_write(tmp_path / "runs" / "x.onnx")  # anywhere else is fine


def test_the_shipped_default_is_the_one_pass_multi_grasp_net():
    """One default for the service, the robot and the simulation: multi-grasp v10; multi-avg is asked for by name."""
    store = manifest.load()
    assert store.default == "multi" and store.entry(store.default).name == "multigrasp-v10"
    assert json.loads((store.models_dir / manifest.MANIFEST_NAME).read_text())["format"] == 2
    assert {e.alias: e.name for e in store.entries} == {
        "multi": "multigrasp-v10", "multi-avg": "multigrasp-v8", "single": "singlegrasp-v3", "objdet": "objdet-v6"}
    assert "checkpoints/multigrasp-v4.pt" in {c.file for c in store.checkpoints}  # replaced: kept as a parent


def test_the_shipped_store_matches_its_files():
    """Every shipped file is there, named by version, and its ONNX metadata agrees with its entry."""
    pytest.importorskip("onnxruntime")
    from service.engine import find_models, read_model_info

    store = manifest.load()  # every named file (models, checkpoints) exists
    assert sorted(p.name for p in store.models_dir.glob("*.onnx")) == sorted(e.file for e in store.entries)
    kept = {e.checkpoint for e in store.entries if e.checkpoint} | {c.file for c in store.checkpoints}
    on_disk = {str(p.relative_to(store.models_dir)) for p in (store.models_dir / "checkpoints").glob("*.pt")}
    assert on_disk == kept  # no checkpoint the manifest does not explain
    for e in store.entries:
        info = read_model_info(store.path(e))  # the ONNX metadata, as the service reads it
        assert (info.alias, info.version) == (e.alias, e.version), e.name
        assert e.figures.get("doc", "").startswith("docs/") and len(e.source_commit) == 40
    assert [i.path for i in find_models(store.models_dir)] == [store.path(e) for e in store.entries]


def test_the_path_entry_point_prints_the_shipped_file_for_scripts(capsys, monkeypatch):
    monkeypatch.chdir(manifest.SHIPPED_MODELS_DIR.parent)
    store = manifest.load()
    assert manifest.main(["path"]) == 0
    assert capsys.readouterr().out.strip() == f"models/{store.entry(store.default).file}"
    assert manifest.main(["path", "multi-avg"]) == 0
    assert capsys.readouterr().out.strip() == f"models/{store.entry('multi-avg').file}"
    assert manifest.main(["path", "nope"]) == 2
    assert "aliases:" in capsys.readouterr().err
    assert manifest.main([]) == 2 and "usage" in capsys.readouterr().err
