"""The run store of a study: one JSON file per finished run, written as it finishes.

A run is identified by its full parameter set, a JSON-able dict (its *spec*). Its key is
the SHA-256 of the spec's canonical JSON (keys sorted, no spaces, no NaN), and its record
lives in ``DIR/runs/<key>.json``. Every file is written atomically (a temporary file in
the same directory, then ``os.replace``), so an interrupted study leaves only complete
records behind and resumes from them.

A record that cannot be used -- not JSON (cut off, edited), not a record, or one whose
key or spec is not the run its file name says (copied under another run's key) -- is
not trusted: `RunStore.get` logs a warning naming the file and the reason, moves the
file into ``DIR/runs/rejected/`` and treats the run as not done, so it runs again. A
record that JSON cannot hold (a NaN or infinite result) is stored as a failed run
whose error says which values (`RunStore.put`).

A key covers a run's parameters: where the FMUs sit is not part of a spec (the same
study may run from another build directory or host; the record names the directory it
ran with), nor is the code inside them. After a change of the model, start the study
in a fresh directory (a synthesis spec holds the hash of the synthesis's and the model
modules' source, `semiactive.synthesis.design_inputs`, so syntheses are redone by
themselves). Two processes writing the same directory do not corrupt it (each file is
replaced whole), they only duplicate work.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from datetime import datetime, timezone
from pathlib import Path

from harness.engine.files import non_finite, write_atomic

log = logging.getLogger(__name__)

#: Record statuses: the run produced its result, or it raised (type and message kept).
OK, FAILED = "ok", "failed"
#: The error type of a record stored as failed because JSON cannot hold its result.
UNSTORABLE = "UnstorableResult"


def canonical(spec: dict) -> str:
    """Canonical JSON of a spec: sorted keys, compact separators, finite numbers only.

    Raises
    ------
    ValueError
        If the spec holds NaN or infinity (they have no canonical JSON form).
    TypeError
        If the spec holds a value JSON cannot represent.
    """
    return json.dumps(spec, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_key(spec: dict) -> str:
    """SHA-256 (hex) of the spec's canonical JSON."""
    return hashlib.sha256(canonical(spec).encode()).hexdigest()


class RunStore:
    """The finished runs of one study directory.

    Parameters
    ----------
    root : str or Path
        The study directory; records go to ``root/runs/``, records set aside to
        ``root/runs/rejected/``.
    """

    def __init__(self, root):
        self.dir = Path(root) / "runs"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.rejected = self.dir / "rejected"

    def path(self, spec: dict) -> Path:
        return self.dir / f"{run_key(spec)}.json"

    def get(self, spec: dict) -> dict | None:
        """The stored record of a run, or None if it has not finished.

        A record file that is not a complete record of this very run is set aside
        (`reject`) and None returned: the run is done again.
        """
        path = self.path(spec)
        try:
            text = path.read_text()
        except FileNotFoundError:
            return None
        problem = self._problem(text, path.stem)
        if problem is None:
            return json.loads(text)
        self.reject(path, problem)
        return None

    @staticmethod
    def _problem(text: str, key: str) -> str | None:
        """Why ``text`` is not a usable record of the run with ``key``, None if it is."""
        try:
            record = json.loads(text)
        except ValueError as e:         # JSONDecodeError, or a bad byte (UnicodeDecodeError)
            return f"not valid JSON ({e}; cut off or edited)"
        if not isinstance(record, dict) or not {"key", "spec", "status"} <= set(record):
            return "not a run record (needs key, spec and status)"
        if record["status"] not in (OK, FAILED):
            return f"status {record['status']!r} is not {OK!r} or {FAILED!r}"
        if record["status"] == OK and "result" not in record or record["status"] == FAILED and "error" not in record:
            return f"a {record['status']!r} record without its {'result' if record['status'] == OK else 'error'}"
        if record["key"] != key:
            return f"its key {str(record['key'])[:12]}... is not the file's {key[:12]}... (copied from another run)"
        try:
            spec_key = run_key(record["spec"])
        except (TypeError, ValueError) as e:
            return f"its spec has no canonical JSON ({e})"
        if spec_key != key:
            return f"its spec is that of run {spec_key[:12]}..., not of the file's {key[:12]}... (copied or edited)"
        return None

    def reject(self, path: Path, reason: str) -> Path | None:
        """Move the record file ``path`` into ``rejected/`` (with the time it was set aside
        in its name) and log a warning naming it and ``reason``; returns the new path, or
        None if another process moved it first."""
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
        self.rejected.mkdir(exist_ok=True)
        target = self.rejected / f"{path.stem}.{stamp}.{os.getpid()}.json"
        try:
            os.replace(path, target)
        except FileNotFoundError:
            return None
        log.warning("run record %s set aside as %s: %s; the run is done again", path, target, reason)
        return target

    def put(self, record: dict) -> dict:
        """Store a record (it carries its ``spec``); returns the record as stored.

        A record JSON cannot hold (a NaN or infinite result, a value of no JSON type) is
        stored as a failed run instead, its error (type `UNSTORABLE`) naming the values.
        """
        try:
            text = json.dumps(record, indent=1, allow_nan=False)
        except (ValueError, TypeError) as e:
            bad = non_finite(record) if isinstance(e, ValueError) else []
            message = (f"result not stored: JSON has no {', '.join(bad) or 'form for it'}" if bad
                       else f"result not stored: {e}")
            record = {k: v for k, v in record.items() if k not in ("result", "error")}
            record.update(status=FAILED, error={"type": UNSTORABLE, "message": message, "traceback": ""})
            text = json.dumps(record, indent=1, allow_nan=False)
        write_atomic(self.path(record["spec"]), text + "\n")
        return record

    def __len__(self) -> int:
        return sum(1 for _ in self.dir.glob("*.json"))
