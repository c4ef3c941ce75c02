"""A command whose output goes into a pipe whose reader has already gone (`cmd | head` after
head has quit): its exit code and what it wrote on stderr."""

from __future__ import annotations

import subprocess


def run_into_a_closed_pipe(argv: list[str], timeout_s: float = 120.0) -> tuple[int, str]:
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read().decode()
    proc.stderr.close()
    return proc.wait(timeout=timeout_s), err
