"""The output folder of a study or an ensemble: the contract of a run folder.

``granmech reproduce`` (and its ``--seeds`` / ``--sizes`` forms) writes many files
into one folder.  Like ``granmech run`` it

* refuses a folder that holds other files than its own (nothing of the user's is
  ever overwritten or deleted);
* refuses a folder that holds a study already, unless ``--resume`` continues it (its
  settings must be the same: the keys that differ are named) or ``--overwrite``
  replaces it (only the files a study writes are removed);
* records, in ``granmech_output.json``, its kind, its settings and the parts that are
  finished, so that a resume keeps every finished part as it is, bit for bit.

The folder is locked while it is worked on (:func:`granmech.runtime.locking.folder_lock`,
taken by the caller).
"""

from __future__ import annotations

import json
import os
import shutil

from ..errors import GranmechError

__all__ = ["MARKER", "claim", "mark_finished", "finished", "sub_flags", "shown_path", "os_reason",
           "make_output_folder"]

#: The record of an output folder: kind, settings, finished parts
MARKER = "granmech_output.json"


def _read(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            record = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GranmechError(f"{os.path.normpath(path)} is damaged ({exc}): use --overwrite to start again") from None
    if not isinstance(record, dict) or not isinstance(record.get("finished"), dict) or "kind" not in record:
        raise GranmechError(f"{os.path.normpath(path)} is not granmech's record of an output folder (edited?): use "
                            "--overwrite to start again")
    return record


def _write(folder: str, record: dict) -> None:
    path = os.path.join(folder, MARKER)
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(record, fh, indent=1, sort_keys=True)
    os.replace(tmp, path)


def _changed(stored: dict, new: dict) -> list[str]:
    keys = sorted(set(stored) | set(new))
    return [k for k in keys if json.dumps(stored.get(k), sort_keys=True) != json.dumps(new.get(k), sort_keys=True)]


def claim(folder: str, kind: str, settings: dict, ours: tuple[str, ...], resume: bool = False,
          overwrite: bool = False) -> dict:
    """Take ``folder`` for an output of ``kind``; returns its record.

    Parameters
    ----------
    folder : str
        The output folder (created if absent).
    kind : str
        ``"study"``, ``"ensemble"``, ...: what the folder holds.
    settings : dict
        Everything that decides the output (JSON values); a resume must give the same.
    ours : tuple of str
        The names (files and folders) this kind writes at the top of the folder: what
        ``overwrite`` removes, and what is not a foreign file.
    resume, overwrite : bool
        Continue the output in the folder, or replace it.

    Raises
    ------
    GranmechError
        A folder with foreign files; an output without ``resume`` or ``overwrite``; a
        resume with other settings or of another kind; a damaged record.
    """
    if resume and overwrite:
        raise GranmechError("--resume continues a study and --overwrite replaces it: give one")
    shown = os.path.normpath(folder)
    os.makedirs(folder, exist_ok=True)
    present = sorted(os.listdir(folder))
    foreign = [name for name in present if name not in ours and name != MARKER and not name.endswith(".tmp")]
    if foreign:
        raise GranmechError(f"{shown} holds files that are not a granmech {kind}'s ({', '.join(foreign[:3])}"
                            f"{', ...' if len(foreign) > 3 else ''}): give a new or empty folder")
    path = os.path.join(folder, MARKER)
    fresh = {"kind": kind, "settings": settings, "finished": {}}
    if os.path.exists(path):
        record = _read(path)
        if record["kind"] != kind:
            raise GranmechError(f"{shown} holds a granmech {record['kind']}, not a {kind}: give another folder")
        if resume:
            changed = _changed(record.get("settings", {}), settings)
            if changed:
                raise GranmechError(f"--resume: the {kind} in {shown} was made with other settings "
                                    f"({', '.join(changed)} differ): give the same options, or --overwrite to start "
                                    "again")
            return record
        if not overwrite:
            raise GranmechError(f"{shown} holds a {kind} already: add --resume to continue it (its finished parts are "
                                "kept), or --overwrite to replace it")
    elif present and not overwrite:  # (an earlier version's output, or one interrupted before its record)
        raise GranmechError(f"{shown} holds the files of a granmech {kind} without its record {MARKER} (an earlier "
                            f"version's, or one stopped at its start): use --overwrite to replace it"
                            f"{'' if resume else ', or give another folder'}")
    if overwrite:
        _remove(folder, ours)
    _write(folder, fresh)
    return fresh


def _remove(folder: str, ours: tuple[str, ...]) -> None:
    for name in ours:
        full = os.path.join(folder, name)
        if os.path.isdir(full) and not os.path.islink(full):
            shutil.rmtree(full)
        elif os.path.lexists(full):
            os.remove(full)


def finished(folder: str, part: str) -> dict | None:
    """The record of a finished ``part`` of the output in ``folder`` (None if not finished)."""
    path = os.path.join(folder, MARKER)
    return _read(path)["finished"].get(part) if os.path.exists(path) else None


def mark_finished(folder: str, part: str, value: dict) -> None:
    """Record ``part`` as finished, with what a resume needs of it (JSON values)."""
    record = _read(os.path.join(folder, MARKER))
    record["finished"][part] = value
    _write(folder, record)


def sub_flags(folder: str, resume: bool) -> tuple[bool, bool]:
    """``(resume, overwrite)`` for an output inside a claimed one (a size's study, a
    seed's): continued where the outer output is resumed and the inner one was
    started (it has its record), started afresh otherwise."""
    again = resume and os.path.exists(os.path.join(folder, MARKER))
    return again, not again


def shown_path(path) -> str:
    """A path as a message shows it: normalised, and relative to the working folder if
    shorter."""
    path = os.path.normpath(str(path))
    try:
        rel = os.path.relpath(path)
    except ValueError:  # another drive (Windows)
        return path
    return rel if len(rel) < len(path) and not rel.startswith("..") else path


def os_reason(exc: OSError) -> str:
    """The reason of an OSError in words ("Permission denied")."""
    return exc.strerror or str(exc)


def make_output_folder(path: str, option: str) -> None:
    """Create the output folder ``path`` (named ``option`` in messages) if missing, or
    raise a one-line GranmechError: no name, a file in its place, not creatable, not
    writable."""
    if not path:
        raise GranmechError(f"{option} needs a folder name, e.g. {option} results")
    shown = shown_path(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise GranmechError(f"{option} {shown}: is a file, not a folder; give a folder (it is created if missing)")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise GranmechError(f"cannot create the folder {shown}: {os_reason(exc)}") from None
    if not os.access(path, os.W_OK):
        raise GranmechError(f"cannot write in {shown}: permission denied")
