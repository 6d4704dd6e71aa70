"""The live view tests' Foxglove WebSocket client: Foxglove's own npm packages, run with node.

``client_dir()`` installs the pinned packages (``npm ci`` from ``js/package-lock.json``) into
``.cache/live_view_js/`` once per lock file, copies ``js/client.mjs`` beside them and returns
that folder; ``run_client(...)`` runs the client and returns its JSON report. Run as a script
it only installs (scripts/setup.sh does so).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SOURCE = Path(__file__).resolve().parent / "js"
CACHE = REPO / ".cache" / "live_view_js"


def client_dir() -> Path:
    lock = (SOURCE / "package-lock.json").read_bytes()
    stamp = CACHE / "node_modules" / f".sar-{hashlib.sha256(lock).hexdigest()[:16]}"
    if not stamp.exists():
        if shutil.which("npm") is None or shutil.which("node") is None:
            raise RuntimeError("node and npm are needed for the live view tests (the Foxglove client)")
        CACHE.mkdir(parents=True, exist_ok=True)
        for name in ("package.json", "package-lock.json"):
            shutil.copy2(SOURCE / name, CACHE / name)
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=CACHE, check=True,
                       timeout=600, stdout=subprocess.DEVNULL)
        stamp.touch()
    # atomically: test files running in parallel (pytest-xdist) may read it meanwhile
    staged = CACHE / f".client.mjs.{os.getpid()}"
    shutil.copy2(SOURCE / "client.mjs", staged)
    os.replace(staged, CACHE / "client.mjs")
    return CACHE


def start_client(url: str, *args: str) -> subprocess.Popen:
    """The client as a process (its JSON report comes on stdout when it ends)."""
    return subprocess.Popen(["node", str(client_dir() / "client.mjs"), url, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def report(process: subprocess.Popen, timeout: float) -> dict:
    out, err = process.communicate(timeout=timeout)
    lines = [line for line in out.splitlines() if line.startswith("{")]
    if not lines:
        raise AssertionError(f"the Foxglove client printed no report (rc {process.returncode}): {err[-2000:]}")
    return json.loads(lines[-1])


if __name__ == "__main__":
    print(client_dir())
    sys.exit(0)
