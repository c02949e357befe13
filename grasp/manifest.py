"""The model store's manifest, ``models/manifest.json``: what each shipped file is, and which one is the default.

One entry per shipped ONNX file: its ``name`` (``multigrasp-v4``), ``role``, the ``alias`` the API calls it
by (``multi``), ``file`` (always ``<name>.onnx``, so files are named by version), ``version``, the ``recipe``
that makes it, the ``source_commit`` that produced it, its training ``checkpoint`` and a few headline
``figures`` with the page they come from.  ``checkpoints`` lists the kept checkpoints that no shipped file
is exported from but a recipe starts from (``multigrasp-v3``, v4's parent).  ``default`` is the one alias
asked for when none is given: the service, the robot client and the simulation's service planner all read it
from here (:func:`default_alias`), and nowhere else states it.  Format 2; format 1 had a ``defaults`` alias per
consumer and is refused.

Pure Python and json, so the service (no torch), the robot (neither torch nor onnxruntime) and the
simulation all read it.  Whether a file's ONNX metadata agrees with its entry is checked by the
service when it loads the folder (``service.engine.find_models``) and by the test of the shipped store.

:func:`ship` is the only writer of a manifest; a recipe's ship stage calls it.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["MANIFEST_NAME", "SHIPPED_MODELS_DIR", "Checkpoint", "Entry", "Manifest",
           "ManifestError", "ShipRefused", "default_alias", "has_manifest", "load", "refuse_store_write", "ship"]

MANIFEST_NAME = "manifest.json"
# The shipped store: the repository's models/ folder, found from this package, not the CWD.
SHIPPED_MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
MODEL_SUFFIX = ".onnx"
FORMAT = 2  # the manifest's "format"; a reader refuses others
FILE_MODE = 0o644  # shipped files are readable by all (mkstemp makes them owner-only)


class ManifestError(ValueError):
    """A manifest that cannot be read or does not describe its folder."""


class ShipRefused(ManifestError):
    """:func:`ship` would replace a shipped file or entry and was not told to (``force=False``)."""


@dataclass(frozen=True)
class Checkpoint:
    """A kept training checkpoint (``file`` relative to the models folder) and why it is kept."""

    name: str
    file: str
    version: str
    source_commit: str
    kept_for: str = ""  # e.g. "parent of multigrasp-v4"


@dataclass(frozen=True)
class Entry:
    """One shipped model file (``file`` relative to the models folder)."""

    name: str
    role: str
    alias: str
    file: str
    version: str
    recipe: str
    source_commit: str
    checkpoint: str = ""  # relative to the models folder; "" when none is kept
    figures: Mapping[str, str] = field(default_factory=dict)  # headline figures, "doc": where they come from


def _versioned(name: str, version: str, what: str) -> list[str]:
    return [] if name.endswith(f"-v{version}") else [f"{what} {name!r} does not end in its version '-v{version}'"]


def _entry_problems(e: Entry) -> list[str]:
    problems = _versioned(e.name, e.version, "name")
    if e.file != e.name + MODEL_SUFFIX:
        problems.append(f"{e.name}: file {e.file!r} is not named by version ({e.name}{MODEL_SUFFIX})")
    for key in ("role", "alias", "recipe", "source_commit"):
        if not getattr(e, key):
            problems.append(f"{e.name}: {key} is empty")
    return problems


@dataclass(frozen=True)
class Manifest:
    """A models folder's manifest, validated (see :func:`load`)."""

    models_dir: Path
    entries: tuple[Entry, ...]
    default: str  # the alias the service, the robot and the simulation ask for when given none
    checkpoints: tuple[Checkpoint, ...] = ()

    def __post_init__(self) -> None:
        problems = [p for e in self.entries for p in _entry_problems(e)]
        problems += [p for c in self.checkpoints for p in _versioned(c.name, c.version, "checkpoint")]
        for key in ("name", "alias", "file"):
            seen = [getattr(e, key) for e in self.entries]
            problems += [f"duplicate {key} {v!r}" for v in sorted({v for v in seen if seen.count(v) > 1})]
        aliases = ", ".join(sorted(e.alias for e in self.entries))
        if not self.default:
            problems.append(f"no default: name the alias asked for when none is given (aliases: {aliases})")
        elif not isinstance(self.default, str) or self.default not in {e.alias for e in self.entries}:
            problems.append(f"default {self.default!r} is not an entry's alias (aliases: {aliases})")
        if problems:
            raise ManifestError(f"{self.models_dir / MANIFEST_NAME}: " + "; ".join(problems))

    def entry(self, key: str) -> Entry:
        """The entry whose alias or name is ``key``; KeyError naming the known aliases otherwise."""
        for e in self.entries:
            if key in (e.alias, e.name):
                return e
        raise KeyError(f"no model {key!r} in {self.models_dir / MANIFEST_NAME} "
                       f"(aliases: {', '.join(e.alias for e in self.entries)})")

    def path(self, entry: Entry | str) -> Path:
        """The file of ``entry`` (an entry, or an alias or name)."""
        return self.models_dir / (entry if isinstance(entry, Entry) else self.entry(entry)).file

    def missing_files(self) -> list[str]:
        """Files the manifest names (models and checkpoints) that are not in its folder."""
        named = [e.file for e in self.entries] + [e.checkpoint for e in self.entries if e.checkpoint]
        named += [c.file for c in self.checkpoints]
        return [f for f in named if not (self.models_dir / f).is_file()]

    def to_json(self) -> dict[str, Any]:
        return {"format": FORMAT, "default": self.default,
                "models": [{**asdict(e), "figures": dict(e.figures)} for e in self.entries],
                "checkpoints": [asdict(c) for c in self.checkpoints]}


def has_manifest(models_dir: Path) -> bool:
    return (Path(models_dir) / MANIFEST_NAME).is_file()


def _records(data: dict, key: str, cls: type, where: Path) -> tuple:
    try:
        return tuple(cls(**r) for r in data.get(key, []))
    except TypeError as e:  # an unknown or missing field
        raise ManifestError(f"{where}: {key}: {e}") from None


def _parse(models_dir: Path, text: str) -> Manifest:
    where = models_dir / MANIFEST_NAME
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ManifestError(f"{where} is not JSON: {e}") from None
    if not isinstance(data, dict):
        raise ManifestError(f"{where}: not a JSON object")
    if data.get("format") == 1 or "defaults" in data:
        raise ManifestError(f"{where}: format 1 (a \"defaults\" alias per consumer) is no longer read; format "
                            f"{FORMAT} has one \"default\" alias for the service, the robot and the simulation")
    if data.get("format") != FORMAT:
        raise ManifestError(f"{where}: format is not {FORMAT}")
    return Manifest(models_dir, _records(data, "models", Entry, where), data.get("default", ""),
                    _records(data, "checkpoints", Checkpoint, where))


def load(models_dir: Path = SHIPPED_MODELS_DIR) -> Manifest:
    """Read and validate ``models_dir/manifest.json``: every named file present, aliases unique, the default one.

    Raises FileNotFoundError when there is no manifest, :class:`ManifestError` for any other problem.
    """
    models_dir = Path(models_dir)
    where = models_dir / MANIFEST_NAME
    if not where.is_file():
        raise FileNotFoundError(f"no model manifest at {where}")
    manifest = _parse(models_dir, where.read_text(encoding="utf-8"))
    missing = manifest.missing_files()
    if missing:
        raise ManifestError(f"{where} names files that are not in {models_dir}: {', '.join(missing)}")
    return manifest


def default_alias(models_dir: Path | None = None) -> str:
    """The model asked for when none is given: ``models_dir``'s manifest's default, else the shipped store's."""
    folder = models_dir if models_dir is not None and has_manifest(models_dir) else SHIPPED_MODELS_DIR
    return load(folder).default


def refuse_store_write(path: Path) -> None:
    """Raise :class:`ManifestError` when ``path`` is in a model store (the shipped ``models/`` or a folder with a
    manifest): files enter a store only through :func:`ship`, so write under ``runs/`` and ship from there."""
    target = Path(path).resolve()
    shipped = SHIPPED_MODELS_DIR.resolve()
    store = shipped if target.is_relative_to(shipped) else target.parent if has_manifest(target.parent) else None
    if store is not None:
        raise ManifestError(f"{path} is in the model store {store}: write it under runs/ and ship it "
                            "(the recipe's ship stage, grasp.manifest.ship)")


def _write_atomic(path: Path, write: Any) -> None:
    """``write(tmp_path)`` into a temporary file beside ``path``, then rename it over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _dump(manifest: Manifest, path: Path) -> None:
    path.write_text(json.dumps(manifest.to_json(), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def _replaced(old: Iterable[Entry], entry: Entry) -> tuple[list[Entry], list[Entry]]:
    """(entries kept, entries ``entry`` replaces: same name, alias or file)."""
    kept, gone = [], []
    for e in old:
        (gone if entry.name == e.name or entry.alias == e.alias or entry.file == e.file else kept).append(e)
    return kept, gone


def _as_entry(entry: Entry | Mapping[str, Any]) -> Entry:
    """``entry`` itself, or one built from a mapping of its fields (``file`` defaults to ``<name>.onnx``)."""
    if isinstance(entry, Entry):
        return entry
    fields = dict(entry)
    fields.setdefault("file", f"{fields.get('name', '')}{MODEL_SUFFIX}")
    try:
        return Entry(**fields)
    except TypeError as e:
        raise ManifestError(f"not a manifest entry: {e}") from None


def ship(models_dir: Path, entry: Entry | Mapping[str, Any], source_file: Path, *,
         checkpoint_file: Path | None = None, default: str | None = None,
         force: bool = False) -> Path:
    """Put ``source_file`` into ``models_dir`` as ``entry.file`` and list it in the manifest; the store's only writer.

    The contract, for a recipe's ship stage:

    * ``entry`` is an :class:`Entry` or a mapping of its fields (``file`` may be left out: ``<name>.onnx``).
      ``entry.file`` must be ``<entry.name>.onnx`` and ``entry.name`` end in ``-v<entry.version>``; the
      entry is validated with the rest of the manifest before anything is written.
    * ``checkpoint_file``, when given, is copied to ``entry.checkpoint`` (which must then be set,
      e.g. ``checkpoints/multigrasp-v9.pt``).  ``default``, when given, becomes the store's default alias
      (e.g. ``entry.alias``); a folder without a manifest needs it.
    * Refuses with :class:`ShipRefused`, writing nothing, when the file or checkpoint already exists, or an
      entry has the same name, alias or file, unless ``force``.  With ``force`` the entry replaces those
      entries; a replaced entry's ONNX file is deleted (it stays in git), its checkpoint is kept and listed
      under ``checkpoints`` as a possible parent.
    * Files are copied to temporary names in ``models_dir`` and renamed into place, and the manifest is
      written to a temporary file and renamed over the old one last, so a reader sees the old manifest or
      the new one, never half of one.
    * It does not open the ONNX file: the service refuses a folder whose files' metadata (``model_name``,
      ``model_version``) disagree with their entries, so a ship stage should check that first.

    Returns the shipped file's path (``load(models_dir)`` reads the new manifest).
    """
    models_dir, entry = Path(models_dir), _as_entry(entry)
    old = load(models_dir) if has_manifest(models_dir) else None
    kept, gone = _replaced(old.entries if old else (), entry)
    targets = [(Path(source_file), entry.file)]
    if checkpoint_file is not None:
        if not entry.checkpoint:
            raise ManifestError(f"{entry.name}: checkpoint_file given but entry.checkpoint is empty")
        targets.append((Path(checkpoint_file), entry.checkpoint))
    elif entry.checkpoint and not (models_dir / entry.checkpoint).is_file():
        raise ManifestError(f"{entry.name}: checkpoint {entry.checkpoint} is not in {models_dir}; pass checkpoint_file")
    problems = [f"{rel} is already shipped in {models_dir}" for _, rel in targets if (models_dir / rel).exists()]
    problems += [f"{entry.name} would replace the shipped entry {e.name} ({e.alias}, {e.file})" for e in gone]
    if problems and not force:
        raise ShipRefused("; ".join(problems) + " (ship with force=True to replace it)")
    checkpoints = [c for c in (old.checkpoints if old else ()) if c.file != entry.checkpoint]
    checkpoints += [Checkpoint(e.name, e.checkpoint, e.version, e.source_commit, f"replaced by {entry.name}")
                    for e in gone if e.checkpoint and e.checkpoint != entry.checkpoint]
    new = Manifest(models_dir, (*kept, entry), default or (old.default if old else ""), tuple(checkpoints))
    for src, rel in targets:
        dest = models_dir / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        _write_atomic(dest, lambda tmp, src=src: shutil.copyfile(src, tmp))
    _write_atomic(models_dir / MANIFEST_NAME, lambda tmp: _dump(new, tmp))
    for e in gone:
        if e.file != entry.file:
            (models_dir / e.file).unlink(missing_ok=True)
    return new.path(entry)


def main(argv: list[str] | None = None) -> int:
    """``python -m grasp.manifest path [ALIAS]``: the shipped file of ALIAS (default: the store's default),
    relative to the working directory when inside it, for shell scripts; 2 with a usage line otherwise."""
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] != "path" or len(args) > 2:
        print("usage: python -m grasp.manifest path [ALIAS]", file=sys.stderr)
        return 2
    store = load()
    try:
        path = store.path(args[1] if len(args) == 2 else store.default)
    except KeyError as e:
        print(e.args[0], file=sys.stderr)
        return 2
    print(os.path.relpath(path) if path.resolve().is_relative_to(Path.cwd().resolve()) else path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
