"""Node processes run BLAS on one thread unless the environment chooses (sar_common.threads).

Each case runs in a fresh interpreter: a BLAS library's thread count is per process."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sar_common.threads import BLAS_THREAD_VARIABLES

PROBE = """
import json
from sar_common.threads import single_threaded_blas
from threadpoolctl import threadpool_info
limited = single_threaded_blas()
print(json.dumps({"limited": limited, "blas": [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]}))
"""


def _probe(**env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    out = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env}, capture_output=True, text=True,
                         check=True, timeout=120)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_blas_is_limited_to_one_thread():
    result = _probe()
    assert result["limited"] and result["blas"] and set(result["blas"]) == {1}


@pytest.mark.parametrize("variable", BLAS_THREAD_VARIABLES)
def test_a_thread_count_the_user_set_is_left_alone(variable):
    assert _probe(**{variable: "2"})["limited"] is False
