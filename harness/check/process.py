"""The runtime checks in a child process (the same interpreter): an FMU that crashes its
host -- pythonfmu 0.7 turns a Python exception into fmi2Fatal and later a double free --
is then reported as a problem instead of killing the checker.

The child prints one result line (`_RESULT` and JSON) on stdout and its phases
(``phase: ...``) on stderr; the last phase names where a crash or a hang happened.
"""
from __future__ import annotations

import json
import logging
import signal
import subprocess
import sys
from pathlib import Path

from harness.check.runtime import runtime_checks

_RESULT = "HARNESS-CHECK-RESULT "          # prefix of the child's result line on stdout
RUNTIME_TIMEOUT = 300.0                     # s, for the child process of one FMU


def child_main() -> None:
    """Entry point of the child process: run the runtime checks, print one result line.

    No exit work-around is needed: the project's FMUs carry the loader that fixes
    pythonfmu 0.7.0's abort at exit (harness.build.loader.install_loader). An FMU without it may
    still abort the child after the result line, which reads as a crash of the FMU.
    """
    # The FMU's messages are in the result; logged to stderr as well (logging's last
    # resort handler) they would mix into a crash report's tail.
    logging.getLogger("harness.engine.fmu").addHandler(logging.NullHandler())
    result = runtime_checks(sys.argv[1])
    sys.stdout.flush()
    sys.stdout.write(_RESULT + json.dumps(result) + "\n")
    sys.stdout.flush()


def runtime_report(path, timeout: float = RUNTIME_TIMEOUT) -> dict:
    """`harness.check.runtime.runtime_checks` in a child process: a crash of the FMU
    becomes a problem; ``{"problems", "notes", "messages"}``."""
    code = "from harness.check.process import child_main; child_main()"
    try:
        # -P: the child imports this installation's harness, not one in the current folder.
        done = subprocess.run([sys.executable, "-P", "-c", code, str(Path(path).resolve())],
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as error:
        phases = [line for line in (error.stderr or b"").decode(errors="replace").splitlines()
                  if line.startswith("phase: ")]
        return {"problems": [f"runtime: no answer within {timeout:g} s; last "
                             f"{phases[-1] if phases else 'phase: none'}"], "notes": [], "messages": []}
    results = [line[len(_RESULT):] for line in done.stdout.splitlines() if line.startswith(_RESULT)]
    if done.returncode == 0 and results:
        return json.loads(results[-1])
    phases = [line[len("phase: "):] for line in done.stderr.splitlines() if line.startswith("phase: ")]
    how = (f"was killed by {signal.Signals(-done.returncode).name}" if done.returncode < 0
           else f"exited with status {done.returncode}")
    tail = " | ".join(line for line in done.stderr.splitlines()[-6:] if not line.startswith("phase: "))
    return {"problems": [f"runtime: the host process {how} during: "
                         f"{phases[-1] if phases else 'start-up'}" + (f" ({tail})" if tail else "")],
            "notes": [], "messages": []}
