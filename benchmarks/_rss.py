"""Peak resident memory of a fresh process, measured with ``/usr/bin/time -v``."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def peak_rss_mib(script: str, spec: dict) -> float | None:
    """Peak RSS (MiB) of ``python script --single SPEC``, or None without /usr/bin/time."""
    if not os.path.exists("/usr/bin/time"):
        return None
    cmd = ["/usr/bin/time", "-v", sys.executable, script, "--single", json.dumps(spec)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    for line in res.stderr.splitlines():
        if "Maximum resident set size" in line:
            return int(line.split(":")[1]) / 1024
    return None
