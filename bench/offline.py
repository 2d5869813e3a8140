"""Offline benchmark (issue 6): the mixed-condition dig in samples/s against two per-sample peers.

Workload
    ``model.pipeline.run_dig(arm, path=tip_path)`` on the standard dig (config ``digging``: the
    standard profile, 7.5 s, sampled at ``digging.sample_rate_hz`` = 1 kHz, 7,501 samples): inverse
    kinematics and cylinder maps (eqs 7-17, 13-15, 20-22), the Alekseeva resistance (eq 4), the mixed
    condition's Newton-Euler dynamics with cylinder and pin forces (eqs 1-3), power and energy (eqs 5-6).
    The path itself is sampled once outside the timing: it is the input. ``run_dig`` with the path
    generation included is reported too (``offline_run_dig_with_path_samples_per_s``).

Peers, on the same URDF (``arm.urdf_text``) and the same states (q, qd, qdd of the workload)
    * Pinocchio ``rnea`` called once per sample from Python (``arm.model`` and one ``data``, reused);
    * MuJoCo ``mj_inverse`` once per sample, the model loaded from the same URDF text with gravity from
      the config, contacts and all constraints (joint limits) disabled, joint damping and armature 0 -
      so ``qfrc_inverse`` is the same rigid-body inverse dynamics (the two peers agree to round-off;
      ``peer_torque_max_rel_diff`` records it every run, and
      ``offline_torque_vs_pinocchio_max_rel_diff`` our vectorised dynamics against the Pinocchio peer).
    The peers compute only the unloaded joint torques: a subset of the workload (no IK, cylinders, soil,
    pins, power), so the ratios offline / peer are conservative.

Heap
    The model runs as the entry points run it: ``excavator_ros.model.heap.keep_heap()`` (glibc keeps
    64 MB of slack above the heap, so a dig reuses the pages of the one before instead of faulting fresh
    ones), for ours and the peers alike. ``offline_samples_per_s_glibc_default_heap`` is the same workload
    timed in a fresh process that never calls it (``python -m bench.offline``): what a script calling
    ``run_dig`` without it gets.

Scaling
    The same workload on paths of 1e3 .. 1e6 samples (same 7.5 s dig, higher sample rate); the slope of
    log(time) against log(samples) by least squares is ``offline_scaling_exponent`` (1 = linear).
"""
from __future__ import annotations

import cProfile
import json
import pstats
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio

from excavator_ros.model import dynamics, heap, pipeline, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config

from bench.harness import median_seconds, ratio

OFFLINE_GOAL_SAMPLES_PER_S = 1e6
OFFLINE_GOAL_OVER_MUJOCO = 5.0


@dataclass(frozen=True)
class OfflineSettings:
    repeats: int
    min_seconds: float
    scaling_sizes: tuple[int, ...]
    profile_top: int = 10


#: The top size stays under digging.max_samples (1e6): at exactly 1e6 samples the model's cap check
#: (duration * rate + 1 <= max_samples) refuses the path by floating-point rounding.
FULL = OfflineSettings(repeats=7, min_seconds=0.2, scaling_sizes=(1_000, 3_000, 10_000, 30_000, 100_000,
                                                                 300_000, 999_000))
QUICK = OfflineSettings(repeats=3, min_seconds=0.05, scaling_sizes=(1_000, 10_000, 100_000))
SMOKE = OfflineSettings(repeats=1, min_seconds=0.0, scaling_sizes=(300, 1_000, 3_000), profile_top=5)


def standard_path(arm: Arm, samples: int | None = None) -> trajectories.TipPath:
    """The standard dig of the config; ``samples`` (>= 2) resamples the same dig to that many points."""
    digging = arm.cfg.digging
    rate_hz = None if samples is None else (samples - 1) / digging.standard_duration_s
    return trajectories.paper_path(arm.cfg, digging.standard_profile, digging.standard_duration_s, rate_hz)


def pinocchio_loop(model: pinocchio.Model, data: pinocchio.Data, q: np.ndarray, qd: np.ndarray,
                   qdd: np.ndarray) -> np.ndarray:
    """Peer 1: joint torques by ``pinocchio.rnea``, one call per sample from Python."""
    tau = np.empty_like(q)
    for i in range(q.shape[0]):
        tau[i] = pinocchio.rnea(model, data, q[i], qd[i], qdd[i])
    return tau


def mujoco_model(urdf_text: str, gravity_m_s2: float) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """MuJoCo model of the URDF set up for inverse dynamics comparable with RNEA (see module doc)."""
    model = mujoco.MjModel.from_xml_string(urdf_text)
    model.opt.gravity[:] = (0.0, 0.0, -gravity_m_s2)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    model.dof_damping[:] = 0.0
    model.dof_armature[:] = 0.0
    return model, mujoco.MjData(model)


def mujoco_loop(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray, qd: np.ndarray,
                qdd: np.ndarray) -> np.ndarray:
    """Peer 2: joint torques by ``mujoco.mj_inverse``, one call per sample from Python."""
    tau = np.empty_like(q)
    for i in range(q.shape[0]):
        data.qpos[:] = q[i]
        data.qvel[:] = qd[i]
        data.qacc[:] = qdd[i]
        mujoco.mj_inverse(model, data)
        tau[i] = data.qfrc_inverse
    return tau


def max_rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a - b| relative to the largest |b| (one scale for the whole series)."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def scaling_exponent(samples: np.ndarray, seconds: np.ndarray) -> float:
    """Least-squares slope of log(seconds) against log(samples)."""
    return float(np.polyfit(np.log(samples), np.log(seconds), 1)[0])


def _profile_rows(stats: dict, keep: Callable[[str], bool], column: int, top: int, calls: int,
                  total_s: float) -> list[dict[str, object]]:
    """The ``top`` pstats entries whose file passes ``keep``, by ``column`` (2 own, 3 cumulative time)."""
    rows = sorted(((key, entry) for key, entry in stats.items() if keep(key[0])),
                  key=lambda item: item[1][column], reverse=True)[:top]
    return [{"function": f"{path.split('/site-packages/')[-1].split('/work/main/')[-1]}:{line}({name})",
             "calls_per_run": entry[1] / calls, "own_ms_per_run": entry[2] / calls * 1e3,
             "cumulative_ms_per_run": entry[3] / calls * 1e3, "cumulative_share": ratio(entry[3], total_s)}
            for (path, line, name), entry in rows]


def profile(fn: Callable[[], object], top: int, calls: int = 3) -> dict[str, object]:
    """Where the time of ``fn`` goes (cProfile over ``calls`` calls, figures per call): the model's own
    functions by cumulative time (which step is slow) and every function by own time (what inside)."""
    profiler = cProfile.Profile()
    profiler.runcall(lambda: [fn() for _ in range(calls)])
    stats = pstats.Stats(profiler).stats
    total_s = sum(entry[2] for entry in stats.values())
    return {"profiled_ms_per_run": total_s / calls * 1e3,
            "model_by_cumulative": _profile_rows(stats, lambda path: "excavator_ros" in path, 3, top, calls,
                                                 total_s),
            "all_by_own": _profile_rows(stats, lambda path: True, 2, top, calls, total_s)}


def scaling(arm: Arm, settings: OfflineSettings) -> dict[str, object]:
    """Workload time against trajectory length and the fitted exponent."""
    sizes, seconds = [], []
    for size in settings.scaling_sizes:
        path = standard_path(arm, size)
        seconds.append(median_seconds(lambda: pipeline.run_dig(arm, path=path), settings.repeats,
                                      settings.min_seconds))
        sizes.append(path.t.shape[0])
    return {"offline_scaling_exponent": scaling_exponent(np.array(sizes), np.array(seconds)),
            "offline_scaling_samples": sizes, "offline_scaling_seconds": seconds}


def standard_dig_seconds(arm: Arm, settings: OfflineSettings) -> float:
    """Median seconds of one standard dig (the workload), path sampled outside the timing."""
    path = standard_path(arm)
    return median_seconds(lambda: pipeline.run_dig(arm, path=path), settings.repeats, settings.min_seconds)


def default_heap_seconds(settings: OfflineSettings) -> float:
    """:func:`standard_dig_seconds` in a fresh process that never calls ``heap.keep_heap`` (this module's
    ``__main__``)."""
    repo = str(Path(__file__).resolve().parent.parent)
    out = subprocess.run([sys.executable, "-m", "bench.offline", json.dumps([settings.repeats, settings.min_seconds])],
                         cwd=repo, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def run(arm: Arm, settings: OfflineSettings) -> dict[str, object]:
    """Every offline figure of issue 6, medians over ``settings.repeats``."""
    heap.keep_heap()
    path = standard_path(arm)
    result = pipeline.run_dig(arm, path=path)
    q, qd, qdd = (np.ascontiguousarray(a, dtype=float) for a in (result.q, result.qd, result.qdd))
    samples = q.shape[0]
    mj_model, mj_data = mujoco_model(arm.urdf_text, arm.cfg.gravity_m_s2)
    pin_data = arm.model.createData()

    offline_s = standard_dig_seconds(arm, settings)
    default_heap_s = default_heap_seconds(settings)
    with_path_s = median_seconds(lambda: pipeline.run_dig(arm), settings.repeats, settings.min_seconds)
    pinocchio_s = median_seconds(lambda: pinocchio_loop(arm.model, pin_data, q, qd, qdd), settings.repeats,
                                 settings.min_seconds)
    mujoco_s = median_seconds(lambda: mujoco_loop(mj_model, mj_data, q, qd, qdd), settings.repeats,
                              settings.min_seconds)
    pinocchio_tau = pinocchio_loop(arm.model, pin_data, q, qd, qdd)
    peer_diff = max_rel_diff(mujoco_loop(mj_model, mj_data, q, qd, qdd), pinocchio_tau)
    ours_diff = max_rel_diff(dynamics.inverse_dynamics(arm, q, qd, qdd).tau, pinocchio_tau)

    figures: dict[str, object] = {
        "offline_samples": samples,
        "offline_samples_per_s": samples / offline_s,
        "offline_run_dig_with_path_samples_per_s": samples / with_path_s,
        "offline_samples_per_s_glibc_default_heap": samples / default_heap_s,
        "offline_heap_top_pad_bytes": heap.TOP_PAD_BYTES,
        "pinocchio_loop_samples_per_s": samples / pinocchio_s,
        "mujoco_loop_samples_per_s": samples / mujoco_s,
        "peer_torque_max_rel_diff": peer_diff,
        "offline_torque_vs_pinocchio_max_rel_diff": ours_diff,
    }
    figures["offline_over_mujoco"] = ratio(figures["offline_samples_per_s"], figures["mujoco_loop_samples_per_s"])
    figures["offline_glibc_default_heap_over_mujoco"] = ratio(figures["offline_samples_per_s_glibc_default_heap"],
                                                              figures["mujoco_loop_samples_per_s"])
    figures["offline_over_pinocchio_loop"] = ratio(figures["offline_samples_per_s"],
                                                   figures["pinocchio_loop_samples_per_s"])
    figures["offline_goal_met"] = bool(figures["offline_samples_per_s"] >= OFFLINE_GOAL_SAMPLES_PER_S
                                       and figures["offline_over_mujoco"] >= OFFLINE_GOAL_OVER_MUJOCO)
    figures.update(scaling(arm, settings))
    figures["offline_profile"] = profile(lambda: pipeline.run_dig(arm, path=path), settings.profile_top)
    return figures


if __name__ == "__main__":
    # the default-heap timing (default_heap_seconds): argv[1] = JSON [repeats, min_seconds]; prints seconds
    repeats, min_seconds = json.loads(sys.argv[1])
    print(standard_dig_seconds(Arm.from_config(load_config()), OfflineSettings(repeats, min_seconds, ())))
