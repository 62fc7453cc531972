"""docs/outputs.md as data, to check that every file and key a command writes is documented.

The page has a section ``## `ladrc-jax COMMAND` `` per command and, in it, a section
``### `FILE` `` per file it writes (``stdout`` for what ``--json`` prints). A file's keys
are the backquoted names in the first cells of the tables in its section; a table whose
first header cell is ``key under `PREFIX` `` lists keys relative to PREFIX; a line ``Keys
as in `FILE` `` (optionally ``under `PREFIX` ``) takes those of another file of the
command. In a key, ``<name>`` stands for any one segment (a scenario, a joint, a field),
``[]`` for the elements of a list, and ``.`` separates the levels of nested JSON objects;
in a file name ``<name>`` stands for any text. CSV files list their columns, NPZ files
their arrays, the same way.
"""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import numpy as np

DOC = Path(__file__).resolve().parent.parent / "docs" / "outputs.md"
_CMD = re.compile(r"^## `ladrc-jax (\w+)`")
_FILE = re.compile(r"^### `([^`]+)`")
_UNDER = re.compile(r"key under `([^`]+)`")
_SAME = re.compile(r"^Keys as in `([^`]+)`(?: under `([^`]+)`)?")


def documented(text: str | None = None) -> dict:
    """{command: {file pattern: [key patterns]}} of the page."""
    text = DOC.read_text() if text is None else text
    out: dict = {}
    cmd = fname = None
    prefix = ""
    for line in text.splitlines():
        if m := _CMD.match(line):
            cmd, fname = m.group(1), None
            out[cmd] = {}
        elif line.startswith("## "):
            cmd = fname = None
        elif cmd and (m := _FILE.match(line)):
            fname = m.group(1)
            out[cmd][fname] = []
        elif cmd and fname and line.startswith("|"):
            first = line.strip("|").split("|")[0].strip()
            if first.startswith("---"):
                continue
            if first == "key" or (m := _UNDER.search(first)):
                prefix = "" if first == "key" else m.group(1) + "."
                continue
            out[cmd][fname] += [prefix + k for k in re.findall(r"`([^`]+)`", first)]
        elif cmd and fname and (m := _SAME.match(line)):
            under = m.group(2) + "." if m.group(2) else ""
            out[cmd][fname] += [
                k[len(under) :] for k in out[cmd][m.group(1)] if k.startswith(under)
            ]
    return out


def _regex(pattern: str) -> re.Pattern:
    parts = re.split(r"(<[^>]+>)", pattern)
    return re.compile("".join(".+" if p.startswith("<") else re.escape(p) for p in parts))


def matches(pattern: str, key: tuple) -> bool:
    """``key`` (a tuple of segments) against a dotted ``pattern``, segment by segment (a
    key's own segments may hold dots: a scenario ``nominal@0.5``)."""
    segs = pattern.split(".")
    if len(segs) != len(key):
        return False
    return all(_regex(p).fullmatch(k) for p, k in zip(segs, key, strict=True))


def flatten(obj, prefix: tuple = ()) -> set:
    """Key paths (tuples of segments) of the leaves of nested JSON; the elements of a list
    of objects as a segment ``key[]``. An empty object has no keys (a key pattern
    ``a.<name>`` covers an empty ``a``)."""
    if isinstance(obj, dict):
        keys: set = set()
        for k, v in obj.items():
            keys |= flatten(v, (*prefix, str(k)))
        return keys
    if isinstance(obj, list) and obj and all(isinstance(v, dict) for v in obj):
        head = (*prefix[:-1], prefix[-1] + "[]")
        return set().union(*(flatten(v, head) for v in obj))
    return {prefix}


def file_keys(path: Path) -> set:
    """The keys of a written file: JSON leaves, CSV columns, NPZ arrays (else none)."""
    if path.suffix == ".json":
        return flatten(json.loads(path.read_text()))
    if path.suffix == ".csv":
        return {(c,) for c in next(csv.reader(io.StringIO(path.read_text())))}
    if path.suffix == ".npz":
        with np.load(path) as z:
            return {(f,) for f in z.files}
    return set()


def undocumented(command: str, out_dir: Path | None = None, stdout: str | None = None) -> list:
    """What a run of ``command`` wrote (files in ``out_dir``, the JSON it printed) that
    docs/outputs.md does not list, as ``"FILE: KEY"`` strings (``"FILE"`` for a file)."""
    doc = documented().get(command)
    if doc is None:
        return [f"no section for ladrc-jax {command}"]
    missing = []
    written = [(p.name, file_keys(p)) for p in sorted(Path(out_dir).iterdir())] if out_dir else []
    if stdout is not None:
        written.append(("stdout", flatten(json.loads(stdout))))
    for name, keys in written:
        pats = [ps for f, ps in doc.items() if _regex(f).fullmatch(name)]
        if not pats:
            missing.append(name)
            continue
        missing += [
            f"{name}: {'.'.join(k)}"
            for k in sorted(keys)
            if not any(matches(p, k) for p in pats[0])
        ]
    return missing
