"""Alekseeva's eq. (4) (soil.py): a hand computation, invariants of the cut, direction and the step form."""
import math

import numpy as np
import pytest

from excavator_ros.model import soil
from excavator_ros.model.config import load_config


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _face(cfg):
    """Toe, along-face unit vector and inward normal, typed here from the muck-pile definition."""
    alpha = cfg.muck_pile.face_angle_rad
    toe = np.array(cfg.muck_pile.toe_xz_m)
    return toe, np.array([math.cos(alpha), math.sin(alpha)]), np.array([math.sin(alpha), -math.cos(alpha)])


def _horizontal_cut(cfg, z0: float, run: float, n: int = 401):
    """A horizontal tip path at height z0 that starts on the face and runs ``run`` metres into the pile."""
    toe, _, _ = _face(cfg)
    x_entry = toe[0] + (z0 - toe[1]) / math.tan(cfg.muck_pile.face_angle_rad)
    x = np.linspace(x_entry, x_entry + run, n)
    xz = np.column_stack((x, np.full(n, z0)))
    t = np.linspace(0.0, 2.0, n)
    vel = np.column_stack((np.full(n, run / 2.0), np.zeros(n)))
    return t, xz, vel, x_entry


def test_eq4_by_hand_on_a_horizontal_cut(cfg):
    """Table 2 set, horizontal path: h, V_s and sum dx are known in closed form; eq. (4) typed out here."""
    z0, run = 1.5, 1.2
    t, xz, vel, x_entry = _horizontal_cut(cfg, z0, run)
    phi = np.full(t.shape, 0.2)
    load = soil.resistance(cfg, t, xz, vel, phi, soil_set="table2")

    alpha = cfg.muck_pile.face_angle_rad
    table2 = cfg.soil.sets["table2"]
    b, capacity = cfg.bucket.width_m, cfg.bucket.capacity_m3
    k = -1                                           # the last sample, 1.2 m into the pile
    travelled = xz[k, 0] - x_entry
    h = travelled * math.sin(alpha)                  # depth normal to the face grows with sin(alpha) dx
    v_s = b * math.cos(alpha) * math.sin(alpha) * travelled ** 2 / 2.0   # b * integral of h ds, ds = cos(a) dx
    f_r = table2.k_p * (table2.k_s_Pa * b * h + table2.mu * table2.N_N
                        + table2.epsilon_N_m3 * (1.0 + v_s / capacity) * b * h * travelled)
    assert load.depth[k] == pytest.approx(h, rel=1e-12)
    assert load.horizontal_travel[k] == pytest.approx(travelled, rel=1e-12)
    assert load.cut_volume[k] == pytest.approx(v_s, rel=1e-12)
    assert load.resistance[k] == pytest.approx(f_r, rel=1e-12)
    assert load.cutting[k] + load.friction[k] + load.filling[k] == pytest.approx(f_r, rel=1e-12)
    assert load.payload_mass[k] == pytest.approx(cfg.material.density_kg_m3 * v_s, rel=1e-12)


def test_a_path_outside_the_pile_meets_no_resistance(cfg):
    toe, u, n = _face(cfg)
    s = np.linspace(0.5, 4.0, 50)
    xz = toe + s[:, None] * u - 0.3 * n              # 0.3 m in front of the face
    vel = np.tile(u, (50, 1))
    load = soil.resistance(cfg, np.linspace(0, 1, 50), xz, vel, np.zeros(50))
    for field in (load.force_xz, load.resistance, load.depth, load.cut_volume, load.payload_mass,
                  load.horizontal_travel):
        assert np.all(field == 0.0)


def _sine_cut(cfg, face_length: float, n: int = 2001):
    """d(s) = D sin(pi s / L) under the face with b * 2 D L / pi = V_b (the full-bucket rule)."""
    toe, u, nrm = _face(cfg)
    depth = math.pi * cfg.bucket.capacity_m3 / (2.0 * cfg.bucket.width_m * face_length)
    s = np.linspace(0.0, face_length, n)
    d = depth * np.sin(math.pi * s / face_length)
    xz = toe + s[:, None] * u + d[:, None] * nrm
    t = np.linspace(0.0, 7.5, n)
    vel = np.gradient(xz, t, axis=0)
    return t, xz, vel


def test_cut_volume_is_the_bucket_capacity_at_the_end_of_a_full_path(cfg):
    t, xz, vel = _sine_cut(cfg, 4.0)
    load = soil.resistance(cfg, t, xz, vel, np.linspace(-0.3, 0.6, t.size))
    assert load.cut_volume[-1] == pytest.approx(cfg.bucket.capacity_m3, rel=1e-5)
    assert np.all(np.diff(load.cut_volume) >= 0.0)
    assert load.resistance[0] == 0.0                                   # starts on the face at its toe
    assert np.all(load.resistance[1:-1] > 0.0)                         # in the pile all along


def test_cut_volume_never_decreases_and_a_retraced_strip_counts_once(cfg):
    t, xz, vel = _sine_cut(cfg, 4.0, n=1001)
    back_and_forth = np.concatenate((xz[:600], xz[400:600][::-1], xz[400:]))
    t2 = np.linspace(0.0, 10.0, back_and_forth.shape[0])
    vel2 = np.gradient(back_and_forth, t2, axis=0)
    load = soil.resistance(cfg, t2, back_and_forth, vel2, np.zeros(t2.size))
    straight = soil.resistance(cfg, t, xz, vel, np.zeros(t.size))
    assert np.all(np.diff(load.cut_volume) >= 0.0)
    assert load.cut_volume[-1] == pytest.approx(straight.cut_volume[-1], rel=1e-12)
    # the retraced stretch still drags the bucket horizontally: more travel than the straight pass
    assert load.horizontal_travel[-1] > straight.horizontal_travel[-1]


def test_force_direction_and_its_tangential_normal_split(cfg):
    t, xz, vel = _sine_cut(cfg, 4.0, n=501)
    phi = np.linspace(-0.3, 0.6, t.size)
    load = soil.resistance(cfg, t, xz, vel, phi)
    beta = phi + cfg.bucket.bottom_angle_rad
    bottom = np.column_stack((np.cos(beta), np.sin(beta)))
    np.testing.assert_allclose(np.sum(load.force_xz * bottom, axis=1), -load.resistance, rtol=1e-12, atol=1e-12)
    speed = np.linalg.norm(vel, axis=1, keepdims=True)
    e_t = vel / speed
    e_n = np.column_stack((-e_t[:, 1], e_t[:, 0]))
    rebuilt = -load.tangential[:, None] * e_t - load.normal[:, None] * e_n
    np.testing.assert_allclose(rebuilt, load.force_xz, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(np.tan(load.digging_angle), vel[:, 1] / vel[:, 0], rtol=1e-10)


def test_step_by_step_state_reproduces_the_whole_path(cfg):
    t, xz, vel = _sine_cut(cfg, 4.0, n=301)
    phi = np.linspace(-0.3, 0.6, t.size)
    whole = soil.resistance(cfg, t, xz, vel, phi)
    state = soil.SoilState(cfg)
    peeked = state.peek(t[0], xz[0], vel[0], phi[0])
    stepped = [state.step(*sample) for sample in zip(t, xz, vel, phi)]
    assert peeked.resistance[0] == stepped[0].resistance[0]
    for name in ("force_xz", "resistance", "cut_volume", "horizontal_travel", "payload_mass"):
        np.testing.assert_allclose(np.concatenate([getattr(s, name) for s in stepped]), getattr(whole, name),
                                   rtol=1e-12, atol=1e-9)
    # peek does not advance the state
    before = state.history
    state.peek(t[-1] + 1.0, xz[-1] + 0.1, vel[-1], phi[-1])
    assert state.history is before


def test_soil_sets_scale_the_terms(cfg):
    t, xz, vel = _sine_cut(cfg, 4.0, n=301)
    phi = np.zeros(t.size)
    si = soil.resistance(cfg, t, xz, vel, phi, soil_set="table2")
    kilo = soil.resistance(cfg, t, xz, vel, phi, soil_set="table2_kilo")
    ratio = cfg.soil.sets["table2_kilo"].k_s_Pa / cfg.soil.sets["table2"].k_s_Pa
    np.testing.assert_allclose(kilo.cutting, ratio * si.cutting, rtol=1e-12)


def test_bad_input_names_the_input(cfg):
    t, xz, vel = _sine_cut(cfg, 4.0, n=11)
    bad = xz.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"tip_xz\[3\]"):
        soil.resistance(cfg, t, bad, vel, np.zeros(11))
    with pytest.raises(ValueError, match="phi has shape"):
        soil.resistance(cfg, t, xz, vel, np.zeros(10))
    with pytest.raises(ValueError, match="soil set 'clay'"):
        soil.resistance(cfg, t, xz, vel, np.zeros(11), soil_set="clay")
