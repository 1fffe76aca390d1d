"""The residuals' measurement-holding bound (smo_residual.c smo_res_hold_bounds): a sensor held between its updates
(radar 10-25 Hz, CAN 50-100 Hz at the bundle's 10 kHz) differs from the true output by at most R_c age dt, R_c a
bound of |dy_c/dt| from the data under the healthy model; each block's bound enters the threshold through |w|.

* the bound holds: on a noise-free closed loop (y~ = the true outputs) held at sensor rates, every block mean's
  holding error is within the block's stored bound;
* it is needed: on a hard-braking drive with CAN at 50 Hz the residuals stay silent with it, and a mutant of the
  C without it (the line that adds it to the threshold removed) raises false alarms;
* fresh data pay nothing: with every sample new the bound is 0 and the thresholds are the formula without it.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from platoon_smo.codegen.binding import Observer, run_update_fields

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="needs a C compiler")

HOLD_LINE = "            for (j = 0; j < SMO_P; ++j) thr += fabs(w[n * SMO_P + j]) * b[SMO_RES_HOLD + j];\n"


@pytest.fixture(scope="module")
def world(tmp_path_factory, build_root):
    """The residual bundle, the closed loop of the paper's design and its parameters."""
    from platoon_smo.codegen.bundle import write_bundle
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.simulation.driver import build_driver

    nd = numeric_design()
    d = tmp_path_factory.mktemp("hold") / "bundle"
    write_bundle(nd, d, residuals=True)
    loop = build_driver(nd, build_root=build_root)
    return {"nd": nd, "dir": d, "loop": loop}


@pytest.fixture(scope="module")
def mutant(world, tmp_path_factory):
    """The residual library without the holding bound in the threshold (its one line removed from the C)."""
    mut = tmp_path_factory.mktemp("hold_mutant") / "bundle"
    shutil.copytree(world["dir"], mut)
    src = (mut / "smo_residual.c").read_text()
    assert src.count(HOLD_LINE) == 1
    (mut / "smo_residual.c").write_text(src.replace(HOLD_LINE, ""))
    for f in [*mut.glob("*.o"), *mut.glob("*.so"), *mut.glob("*.a")]:
        f.unlink()
    subprocess.run(["make", "-s", "-C", str(mut), "libsmo.so"], check=True, capture_output=True)
    return mut / "libsmo.so"


def _drive(world, T: float, rates, noise: float = 1.0, seed: int = 3, loop=None, **run_kw):
    """A hard-braking leader (simulation.profiles), 2 cars: (U, Y held at ``rates``, Y true) at the bundle's dt
    (``loop``, ``run_kw``: another compiled loop and its run's detector; ``runs["held_alarm"]`` its alarms)."""
    from platoon_smo.simulation.loop import LoopInputs, measurement_zeta_bar
    from platoon_smo.simulation.plant import build_platoon
    from platoon_smo.simulation.profiles import initial_speed, leader_drive, platoon_at_speed
    from platoon_smo.simulation.rates import SensorRates

    P = world["nd"].params
    dt, K = P.dt, int(round(T / P.dt))
    pl = platoon_at_speed(build_platoon(P, 2, dt), initial_speed("hard_brake"))
    d = leader_drive("hard_brake", pl, K, seed).d
    zb = noise * np.asarray(measurement_zeta_bar(world["nd"], P.zeta_bar), float)
    runs = {}
    for name, r in (("held", rates), ("fresh", None)):
        hs = {} if r is None else SensorRates(*r).holds(dt)
        res = (loop or world["loop"]).run(pl, LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), 0, d, seed, 1, zb, K,
                                                         **hs), **run_kw)
        runs[name] = (np.column_stack([res.u_recv, res.pair[:, 1, 3]]), res.y_meas.copy())
        runs[name + "_alarm"] = res.alarm.copy()
        # the true outputs of the same run (the controller reads the held values too: its own trajectory)
        runs[name + "_true"] = np.column_stack([res.gap, res.rel_speed, res.pair[:, 1, 1], res.pair[:, 1, 2]])
    return runs


def _residual_run(lib, U, Y):
    obs = Observer(lib)
    obs.init(y_meas=Y[0])
    return run_update_fields(obs, U, Y, 100_000, ["alarm_mask", "residual", "residual_threshold"])


def test_every_block_mean_holding_error_is_within_its_bound(world):
    """Noise-free, held at radar 10 Hz and CAN 50 Hz: per block, |mean(held) - mean(true)| <= the stored bound."""
    runs = _drive(world, 12.0, (10.0, 50.0, 0.0), noise=0.0)
    (U, Yh), Yt = runs["held"], runs["held_true"]
    from platoon_smo.codegen.residual import block_samples

    obs = Observer(world["dir"])
    obs.init(y_meas=Yh[0])
    D = block_samples(world["nd"].params.dt)
    p = Yh.shape[1]
    stride_hold = None
    worst = np.zeros(p)
    checked = 0
    for k0 in range(0, len(U) - D + 1, D):
        obs.run_update(U[k0:k0 + D], Yh[k0:k0 + D])
        res = obs.state().res
        ring = np.ctypeslib.as_array(res.ring)
        if stride_hold is None:
            stride_hold = ring.shape[1] - p  # the holding bounds are the last SMO_P entries of a block
        slot = ring[(res.head - 1) % ring.shape[0]]
        err = np.abs(Yh[k0:k0 + D].mean(axis=0) - Yt[k0:k0 + D].mean(axis=0))
        bound = slot[stride_hold:]
        if k0 >= 20 * D:  # after the memory has its first blocks
            assert np.all(err <= bound + 1e-12), (k0, err, bound)
            worst = np.maximum(worst, np.where(bound > 0, err / np.where(bound > 0, bound, 1), 0))
            checked += 1
    assert checked > 1000 and np.any(worst > 0.05)  # the bound is met and not vacuous on every channel held


def test_held_sensors_on_a_hard_brake_need_the_bound(world, mutant):
    """CAN at 50 Hz, radar 10 Hz, a -4..-6 m/s^2 brake: silent with the bound; the mutant without it alarms."""
    U, Y = _drive(world, 20.0, (10.0, 50.0, 0.0))["held"]
    assert not (_residual_run(world["dir"], U, Y)["alarm_mask"] >> 16).any()
    assert (_residual_run(mutant, U, Y)["alarm_mask"] >> 16).any()


def test_fresh_samples_pay_nothing(world, mutant):
    """Every sample new (no hold): the thresholds of the mutant without the bound, bit for bit, once the first block
    has left every window (its first sample's age is unknown: counted as the cap); a hold raises them."""
    from platoon_smo.codegen.residual import longest_window_s

    runs = _drive(world, 6.0, (20.0, 100.0, 0.0))
    fresh = _residual_run(world["dir"], *runs["fresh"])
    k = int(round((longest_window_s(world["nd"].params.dt) + 0.05) / world["nd"].params.dt))
    assert np.array_equal(fresh["residual_threshold"][k:], _residual_run(mutant, *runs["fresh"])["residual_threshold"][k:])
    held = _residual_run(world["dir"], *runs["held"])
    assert np.all(held["residual_threshold"][-1] > fresh["residual_threshold"][-1])


def _residual_run_cfg(lib, U, Y, **cfg):
    obs = Observer(lib)
    obs.init(y_meas=Y[0], **cfg)
    return run_update_fields(obs, U, Y, 100_000, ["alarm", "alarm_mask"])


def test_held_v2v_is_inside_the_bound_with_n_age(world, tmp_path_factory):
    """V2V at 10 Hz held through a hard brake (radar 20 Hz, CAN 100 Hz, seed 6): with cfg.n_age = cfg.n_bridge (the
    integrator's setting for held messages) the residuals stay silent; with n_age = 0 (every u_prev taken as fresh)
    the u_prev residual alarms.  The closed loop with a held V2V stream runs the first: its alarms are the replay's."""
    from platoon_smo.codegen.bundle import bridge_samples
    from platoon_smo.simulation.driver import build_driver

    loop = build_driver(world["nd"], build_root=tmp_path_factory.mktemp("hold_v2v_build"), residuals=True)
    runs = _drive(world, 20.0, (20.0, 100.0, 10.0), seed=6, loop=loop, detector="policy", start="measurement")
    U, Y = runs["held"]
    nb = bridge_samples(world["nd"].params.dt)
    covered = _residual_run_cfg(world["dir"], U, Y, n_age=nb)
    assert not (covered["alarm_mask"] >> 16).any()
    fresh = _residual_run_cfg(world["dir"], U, Y, n_age=0)
    names = Observer(world["dir"]).residuals.names
    assert (fresh["alarm_mask"] >> (16 + names.index("u_prev")) & 1).any()
    assert np.array_equal(runs["held_alarm"].astype(bool), covered["alarm"].astype(bool))
    assert not np.array_equal(runs["held_alarm"].astype(bool), fresh["alarm"].astype(bool))  # the rule is in force
