"""model.heap.keep_heap: with it, a repeated standard dig reuses its heap pages instead of faulting fresh
ones from the kernel (the page-fault count is the invariant; no time is asserted)."""
from __future__ import annotations

import json
import platform
import subprocess
import sys

import pytest

from excavator_ros.model import heap

pytestmark = pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                                reason="M_TOP_PAD is a glibc malloc parameter")

FAULTS_PER_DIG = """
import json, resource, sys
from excavator_ros.model import heap, pipeline
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config
if sys.argv[1] == "keep":
    assert heap.keep_heap()
arm = Arm.from_config(load_config())
path = pipeline.dig_path(arm.cfg, arm.cfg.digging.standard_profile, None, None, None)
for _ in range(3):
    pipeline.run_dig(arm, path=path)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(5):
    pipeline.run_dig(arm, path=path)
print(json.dumps((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5))
"""


def faults_per_dig(mode: str) -> float:
    out = subprocess.run([sys.executable, "-c", FAULTS_PER_DIG, mode], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_keep_heap_removes_the_page_faults_of_a_repeated_dig():
    default, kept = faults_per_dig("default"), faults_per_dig("keep")
    assert default > 100, default          # glibc trims the heap after a dig: the next one faults
    assert kept < 0.1 * default, (kept, default)


def test_keep_heap_is_idempotent():
    assert heap.keep_heap() and heap.keep_heap()
