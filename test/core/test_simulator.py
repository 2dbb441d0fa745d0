"""The ROS-free simulator: fixed-rate physics, command timeout, NaN rejection, camera effects."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from dhc_ros.core.camera_mount import CameraMount
from dhc_ros.core.lens import Lens
from dhc_ros.core.render import load_texture
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.simulator import SimConfig, Simulator
from dhc_ros.core.vehicle import BaseDynamics, Limits, integrate_twist, saturate

SC = paper_scenario()
TEXTURE = load_texture('motorcycle_left')
# A small camera keeps the many-frame tests fast; the geometry is tested in test_render.
SMALL = dataclasses.replace(SC, camera=dataclasses.replace(SC.camera, fx=129.3, fy=129.1, cx=79.5,
                                                             cy=59.5, width=160, height=120))


def make(config=None, scenario=SC):
    return Simulator(scenario, TEXTURE, config or SimConfig())


def test_a_command_moves_the_body_frame_vehicle():
    sim = make()
    sim.advance(10.0)  # anchors the physics clock
    assert sim.command((0.5, 0.0, 0.0), 10.0)
    sim.advance(10.4)
    psi = SC.start[2]
    np.testing.assert_allclose(sim.pose, [SC.start[0] + 0.2 * math.cos(psi),
                                          SC.start[1] + 0.2 * math.sin(psi), psi], atol=1e-9)
    np.testing.assert_allclose(sim.twist, [0.5, 0.0, 0.0])


def test_fixed_steps_do_not_depend_on_how_time_is_sliced():
    a, b = make(), make()
    for s in (a, b):
        s.advance(0.0)
        s.command((0.3, -0.2, 0.4), 0.0)
    a.advance(0.45)
    t = 0.0
    for dt in (0.013, 0.027, 0.001, 0.2, 0.059, 0.15):
        t += dt
        b.advance(t)
    np.testing.assert_allclose(a.pose, b.pose, atol=1e-12)
    assert a.time == pytest.approx(0.45) and b.time == pytest.approx(0.45)
    np.testing.assert_allclose(a.pose, integrate_twist(SC.start, (0.3, -0.2, 0.4), 0.45), atol=1e-9)


def test_vehicle_stops_after_cmd_timeout():
    sim = make(SimConfig(cmd_timeout=0.5))
    sim.advance(0.0)
    sim.command((0.4, 0.0, 0.0), 0.0)
    sim.advance(1.0)
    moved = np.hypot(*(sim.pose[:2] - np.array(SC.start[:2])))
    # Steps that start while the command is at most 0.5 s old: 0.5 s of motion, +- one step.
    assert 0.4 * 0.5 - 1e-9 <= moved <= 0.4 * 0.51 + 1e-9
    still = sim.pose.copy()
    sim.advance(3.0)
    np.testing.assert_array_equal(sim.pose, still)
    np.testing.assert_array_equal(sim.twist, [0.0, 0.0, 0.0])


def test_commands_at_10hz_keep_it_moving():
    sim = make(SimConfig(cmd_timeout=0.5))
    sim.advance(0.0)
    for k in range(20):
        sim.command((0.0, 0.0, 0.3), 0.1 * k)
    sim.advance(2.0)
    assert sim.pose[2] == pytest.approx(SC.start[2] + 0.3 * 2.0, abs=1e-9)


def test_nan_commands_are_ignored_and_counted():
    clean, dirty = make(), make()
    for s in (clean, dirty):
        s.advance(0.0)
        s.command((0.3, 0.1, 0.2), 0.0)
    assert not dirty.command((float('nan'), 0.0, 0.0), 0.2)
    assert not dirty.command((0.0, float('inf'), 0.0), 0.3)
    assert dirty.rejected_commands == 2 and clean.rejected_commands == 0
    for s in (clean, dirty):
        s.advance(0.8)
        s.advance(1.5)
    # As if the bad messages never came: the first command runs into its own timeout.
    np.testing.assert_array_equal(clean.pose, dirty.pose)
    assert not np.allclose(clean.pose, SC.start)


def test_commands_are_saturated_per_axis():
    sim = make(SimConfig(limits=Limits(vx_max=0.5, vy_max=0.2, wz_max=0.1)))
    sim.advance(0.0)
    sim.command((5.0, -5.0, 5.0), 0.0)
    sim.advance(0.3)
    np.testing.assert_allclose(sim.pose, integrate_twist(SC.start, (0.5, -0.2, 0.1), 0.3), atol=1e-9)
    np.testing.assert_allclose(sim.twist, [0.5, -0.2, 0.1])


def test_clock_jumps_are_not_replayed():
    sim = make(SimConfig(max_catch_up=1.0))
    sim.advance(0.0)
    sim.command((0.5, 0.0, 0.0), 0.0)
    assert sim.advance(0.2) == 20
    pose = sim.pose.copy()
    assert sim.advance(100.0) == 0 and sim.skipped_gaps == 1
    np.testing.assert_array_equal(sim.pose, pose)
    assert sim.advance(50.0) == 0 and sim.skipped_gaps == 2  # backwards


def test_reset_restores_start_and_clears_the_command():
    sim = make()
    sim.advance(0.0)
    sim.command((0.5, 0.5, 0.5), 0.0)
    sim.advance(0.3)
    sim.reset(now=0.3)
    np.testing.assert_array_equal(sim.pose, SC.start)
    sim.advance(0.6)
    np.testing.assert_array_equal(sim.pose, SC.start)
    sim.reset((1.0, 2.0, 0.5), now=0.6)
    np.testing.assert_array_equal(sim.pose, [1.0, 2.0, 0.5])
    with pytest.raises(ValueError):
        sim.reset((1.0, float('nan'), 0.0))


def test_capture_renders_the_pose_at_capture_time():
    sim = make()
    sim.advance(0.0)
    sim.command((0.5, 0.0, 0.2), 0.0)
    frame = sim.capture(0.255)  # between two physics steps
    np.testing.assert_allclose(frame.pose, integrate_twist(SC.start, (0.5, 0.0, 0.2), 0.255), atol=1e-9)
    assert frame.stamp == 0.255 and sim.time == pytest.approx(0.25)
    np.testing.assert_array_equal(frame.image, sim.renderer.render(frame.pose))
    mono = sim.capture(0.255, mono=True)
    assert mono.image.shape == (480, 640) and mono.image.dtype == np.uint8
    np.testing.assert_array_equal(sim.goal_image(), sim.renderer.render(SC.goal))


def test_gaussian_noise_has_the_set_deviation_and_is_seeded():
    sim = make(SimConfig(noise_std=4.0, seed=3), SMALL)
    clean = sim.render().astype(int)
    f1, f2 = sim.capture(0.0), sim.capture(0.1)
    mid = (clean > 20) & (clean < 235)  # away from saturation
    for f in (f1, f2):
        d = f.image.astype(int) - clean
        assert abs(d[mid].std() - 4.0) < 0.2 and abs(d[mid].mean()) < 0.1
    assert not np.array_equal(f1.image, f2.image)
    again = make(SimConfig(noise_std=4.0, seed=3), SMALL)
    np.testing.assert_array_equal(again.capture(0.0).image, f1.image)
    other = make(SimConfig(noise_std=4.0, seed=4), SMALL)
    assert not np.array_equal(other.capture(0.0).image, f1.image)
    mono = sim.capture(0.2, mono=True).image
    assert mono.shape == (120, 160)


def test_frames_are_dropped_with_the_set_probability():
    sim = make(SimConfig(drop_probability=0.3, seed=1), SMALL)
    got = [sim.capture(0.01 * k) for k in range(600)]
    dropped = sum(f is None for f in got)
    assert dropped == sim.dropped_frames
    # Binomial(600, 0.3): standard deviation 11 frames.
    assert abs(dropped - 180) < 45
    sim.configure(dataclasses.replace(sim.config, drop_probability=0.0))
    assert all(sim.capture(7.0 + 0.01 * k) is not None for k in range(20))
    sim.configure(dataclasses.replace(sim.config, drop_probability=1.0))
    assert all(sim.capture(8.0 + 0.01 * k) is None for k in range(20))


def test_occluded_target_shows_background_only():
    sim = Simulator(SMALL, TEXTURE, SimConfig(occlude_target=True), background=40)
    assert np.all(sim.capture(0.0).image == 40)
    assert np.all(sim.capture(0.1, mono=True).image == 40)
    sim.configure(dataclasses.replace(sim.config, occlude_target=False))
    assert not np.all(sim.capture(0.2).image == 40)


def test_configure_keeps_the_state_and_new_rate_takes_over():
    sim = make()
    sim.advance(0.0)
    sim.command((0.2, 0.0, 0.0), 0.0)
    sim.advance(0.1)
    sim.configure(dataclasses.replace(sim.config, physics_rate=50.0))
    assert sim.advance(0.2) == 5
    np.testing.assert_allclose(sim.pose, integrate_twist(SC.start, (0.2, 0.0, 0.0), 0.2), atol=1e-9)


@pytest.mark.parametrize('field,value', [('physics_rate', 0.0), ('cmd_timeout', -1.0),
                                         ('noise_std', -0.5), ('drop_probability', 1.5),
                                         ('max_catch_up', float('nan'))])
def test_bad_config_is_refused(field, value):
    with pytest.raises(ValueError, match=field):
        SimConfig(**{field: value})


def test_new_limits_apply_to_the_command_in_force():
    sim = make(SimConfig(limits=Limits(1.0, 1.0, 1.0)))
    sim.advance(0.0)
    sim.command((0.8, 0.0, 0.0), 0.0)
    np.testing.assert_allclose(sim.twist, [0.8, 0.0, 0.0])
    sim.configure(dataclasses.replace(sim.config, limits=Limits(0.3, 1.0, 1.0)))
    np.testing.assert_allclose(sim.twist, [0.3, 0.0, 0.0])


# --- the base's dynamics (SimConfig.base) ---------------------------------------------------
def based(**dyn) -> Simulator:
    return make(SimConfig(base=BaseDynamics(**dyn)))


def velocities(sim, t_end, dt=0.01):
    """Velocity after every physics step up to t_end: [(physics time, (vx, vy, wz)), ...]."""
    out = []
    while sim.time < t_end - 1e-9:
        sim.advance(sim.time + dt)
        out.append((sim.time, sim.velocity.copy()))
    return out


def ideal_reference(events, dt=0.01, timeout=0.5, limits=Limits()):  # noqa: B008 (frozen)
    """Today's ideal base, written out: fixed steps, each holding the last finite command
    (saturated) while it is at most `timeout` old at the step's start, zero otherwise."""
    pose, t0, steps, cmd, cmd_t = np.array(SC.start, dtype=float), None, 0, None, -math.inf
    held, trace = np.zeros(3), []
    for kind, t, u in events:
        if t0 is None:
            t0 = t
        else:
            n = max(0, int(math.floor((t - (t0 + steps * dt)) / dt + 1e-9)))
            for _ in range(n):
                ts = t0 + steps * dt
                held = np.zeros(3) if cmd is None or ts - cmd_t > timeout else saturate(cmd, limits)
                pose = integrate_twist(pose, held, dt)
                steps += 1
        if kind == 'cmd' and np.all(np.isfinite(u)):
            cmd, cmd_t = np.asarray(u, dtype=float), t
        trace.append((pose.copy(), held.copy()))
    return trace


def test_default_base_is_todays_ideal_base_bit_for_bit():
    rng = np.random.default_rng(11)
    t, events = 5.0, [('advance', 5.0, None)]
    for _ in range(1500):
        t += float(rng.uniform(0.0, 0.07)) + (0.6 if rng.random() < 0.02 else 0.0)  # some timeouts
        r = rng.random()
        if r < 0.4:
            events.append(('cmd', t, rng.uniform(-0.8, 0.8, 3)))
        elif r < 0.43:
            events.append(('cmd', t, np.array([np.nan, 0.1, 0.0])))
        else:
            events.append(('advance', t, None))
    sim = make()
    assert sim.config.base == BaseDynamics()
    for (kind, t, u), (pose, held) in zip(events, ideal_reference(events), strict=True):
        sim.command(u, t) if kind == 'cmd' else sim.advance(t)
        np.testing.assert_array_equal(sim.pose, pose)
        np.testing.assert_array_equal(sim.velocity, held)  # what odom reports
    assert np.linalg.norm(sim.pose[:2] - SC.start[:2]) > 1.0  # it did move


def test_a_command_acts_only_after_the_actuation_delay():
    sim = based(actuation_delay=0.08)
    sim.advance(0.0)
    trace = velocities(sim, 0.01)
    sim.command((0.5, 0.0, 0.2), 0.013)  # takes effect at 0.093
    trace += velocities(sim, 0.21)
    sim.command((0.1, 0.0, 0.0), 0.213)  # takes effect at 0.293
    trace += velocities(sim, 0.5)
    assert len(trace) == 50
    for t, v in trace:
        if t <= 0.093:
            np.testing.assert_array_equal(v, [0.0, 0.0, 0.0])  # not before the delay
        elif 0.1 - 1e-9 <= t <= 0.29 + 1e-9:
            np.testing.assert_array_equal(v, [0.5, 0.0, 0.2])  # the first, past its successor's arrival
        elif t >= 0.3 - 1e-9:
            np.testing.assert_array_equal(v, [0.1, 0.0, 0.0])
    np.testing.assert_array_equal(trace[9][1], [0.5, 0.0, 0.2])  # the step [0.09, 0.10) has it
    np.testing.assert_array_equal(trace[29][1], [0.1, 0.0, 0.0])  # and [0.29, 0.30) the second


def test_the_timeout_is_delayed_with_the_command():
    sim = make(SimConfig(cmd_timeout=0.5, base=BaseDynamics(actuation_delay=0.1)))
    sim.advance(0.0)
    sim.command((0.4, 0.0, 0.0), 0.0)
    moving = [t for t, v in velocities(sim, 1.5) if v[0] > 0]
    # In force from the step [0.1, 0.11) in which it takes effect to the one starting 0.5 s
    # after that (without the delay: [0.0, 0.01) to [0.5, 0.51)); times are the steps' ends.
    assert moving[0] == pytest.approx(0.11) and moving[-1] == pytest.approx(0.61)


def test_lag_covers_63_percent_of_a_step_in_one_time_constant_at_any_rate():
    for rate in (100.0, 1000.0):
        sim = make(SimConfig(physics_rate=rate, base=BaseDynamics(time_constant=(0.1, 0.2, 0.4))))
        sim.advance(0.0)
        target = np.array([0.4, -0.3, 0.2])
        sim.command(target, 0.0)
        for tau, axis in ((0.1, 0), (0.2, 1), (0.4, 2)):
            sim.advance(tau)
            assert sim.time == pytest.approx(tau)
            assert sim.velocity[axis] / target[axis] == pytest.approx(1 - math.exp(-1.0), rel=1e-9)
        np.testing.assert_array_equal(sim.twist, target)  # the command itself is unchanged


def test_lag_displacement_is_the_integral_of_the_step_response():
    sim = based(time_constant=(0.2, 0.2, 0.2))
    sim.advance(0.0)
    sim.command((0.5, 0.0, 0.0), 0.0)
    sim.advance(0.4)
    # Each step holds its end velocity: sum of 0.5 (1 - e^(-k dt/tau)) dt, k = 1..40;
    # within dt/2 of the continuous 0.5 (T - tau (1 - e^(-T/tau))).
    held = sum(0.5 * (1 - math.exp(-0.01 * k / 0.2)) * 0.01 for k in range(1, 41))
    moved = np.hypot(*(sim.pose[:2] - np.array(SC.start[:2])))
    assert moved == pytest.approx(held, rel=1e-9)
    assert abs(moved - 0.5 * (0.4 - 0.2 * (1 - math.exp(-2.0)))) < 0.5 * 0.01


def test_acceleration_never_exceeds_the_limit_and_the_target_is_reached():
    limit = np.array([1.0, 0.5, 2.0])
    sim = make(SimConfig(limits=Limits(1.0, 1.0, 1.0), cmd_timeout=0.5,
                         base=BaseDynamics(time_constant=(0.05, 0.0, 0.1), max_accel=tuple(limit),
                                           velocity_noise=(0.05, 0.05, 0.05), actuation_delay=0.03)))
    rng = np.random.default_rng(2)
    sim.advance(0.0)
    v_prev, t, checked = np.zeros(3), 0.0, 0
    for _ in range(200):  # steps, reversals and timeouts (no command for up to 1 s)
        sim.command(rng.uniform(-1.0, 1.0, 3), t)
        t += float(rng.choice([0.05, 0.3, 1.0]))
        for _, v in velocities(sim, t):
            assert np.all(np.abs(v - v_prev) <= limit * 0.01 * (1 + 1e-12)), (v, v_prev)
            v_prev, checked = v, checked + 1
    assert checked > 9000
    ramp = make(SimConfig(cmd_timeout=10.0, base=BaseDynamics(max_accel=(1.0, 1.0, 2.0))))
    ramp.advance(0.0)
    ramp.command((0.5, -0.5, 0.5), 0.0)
    ramp.advance(0.25)
    np.testing.assert_allclose(ramp.velocity, [0.25, -0.25, 0.5], atol=1e-12)  # yaw already there
    ramp.advance(0.8)
    np.testing.assert_array_equal(ramp.velocity, [0.5, -0.5, 0.5])  # exactly, not within rounding


def test_a_stale_command_ramps_down_to_zero_through_the_dynamics():
    sim = make(SimConfig(cmd_timeout=0.5, base=BaseDynamics(max_accel=(1.0, 1.0, 1.0))))
    sim.advance(0.0)
    sim.command((0.5, 0.0, 0.0), 0.0)
    trace = dict((round(t, 2), v[0]) for t, v in velocities(sim, 1.5))
    assert trace[0.5] == pytest.approx(0.5)
    assert trace[0.76] == pytest.approx(0.25)  # timed out after 0.51: braking at 1 m/s^2
    assert trace[1.01] == 0.0 and trace[1.5] == 0.0


NOISE_TARGET = (0.2, -0.1, 0.3)


def noise_run(seed=0, tau=0.1, std=(0.02, 0.01, 0.05), seconds=60.0):
    sim = make(SimConfig(seed=seed, cmd_timeout=1000.0,
                         base=BaseDynamics(time_constant=(tau,) * 3, velocity_noise=std)))
    sim.advance(0.0)
    sim.command(NOISE_TARGET, 0.0)
    return sim, np.array([v for _, v in velocities(sim, seconds)])


@pytest.mark.parametrize('tau', [0.0, 0.1])
def test_velocity_noise_has_the_set_deviation_and_the_lags_correlation(tau):
    std = np.array([0.02, 0.01, 0.05])
    _, v = noise_run(tau=tau, std=tuple(std))
    dev = v[100:] - NOISE_TARGET  # after 10 time constants
    # 5900 samples, ~300 independent ones at tau = 0.1 s: a few % error of the deviation.
    np.testing.assert_allclose(dev.std(axis=0), std, rtol=0.15)
    assert np.all(np.abs(dev.mean(axis=0)) < 0.25 * std)
    rho = [np.corrcoef(dev[:-1, i], dev[1:, i])[0, 1] for i in range(3)]
    np.testing.assert_allclose(rho, math.exp(-0.01 / tau) if tau else 0.0, atol=0.05)


def test_velocity_noise_repeats_with_the_seed_and_leaves_the_camera_stream_alone():
    a, va = noise_run(seed=3, seconds=2.0)
    b, vb = noise_run(seed=3, seconds=2.0)
    c, vc = noise_run(seed=4, seconds=2.0)
    np.testing.assert_array_equal(va, vb)
    np.testing.assert_array_equal(a.pose, b.pose)
    assert not np.array_equal(va, vc)
    # Looking at the pose between steps (a camera frame) does not change the run.
    d = make(SimConfig(seed=3, cmd_timeout=1000.0,
                       base=BaseDynamics(time_constant=(0.1,) * 3, velocity_noise=(0.02, 0.01, 0.05))))
    d.advance(0.0)
    d.command(NOISE_TARGET, 0.0)
    for k in range(1, 41):
        t = 0.05 * k + 0.004
        d.advance(t)
        p = d.pose_at(t)  # draws the next step's noise ...
        np.testing.assert_array_equal(d.pose_at(t), p)  # ... once
    d.advance(2.0)
    np.testing.assert_array_equal(d.pose, a.pose)
    # The frame drops draw from the seed's own stream, the same with the base's noise on.
    drops = []
    for base in (BaseDynamics(), BaseDynamics(velocity_noise=(0.1, 0.1, 0.1))):
        sim = make(SimConfig(seed=3, drop_probability=0.5, base=base), SMALL)
        sim.advance(0.0)
        sim.command((0.2, 0.0, 0.0), 0.0)
        drops.append([sim.capture(0.033 * k, mono=True) is None for k in range(60)])
    assert drops[0] == drops[1]


def test_a_frame_between_steps_shows_the_pose_on_the_steps_own_motion():
    sim = based(time_constant=(0.2, 0.3, 0.1), velocity_noise=(0.05, 0.05, 0.05))
    sim.advance(0.0)
    sim.command((0.5, 0.2, 0.4), 0.0)
    sim.advance(0.255)
    before, mid = sim.pose.copy(), sim.capture(0.255, mono=True).pose
    sim.advance(0.26)
    # The step [0.25, 0.26) holds the velocity it ends with; the frame saw half of it.
    np.testing.assert_allclose(mid, integrate_twist(before, sim.velocity, 0.005), atol=1e-15)
    np.testing.assert_allclose(sim.pose, integrate_twist(before, sim.velocity, 0.01), atol=1e-15)


def test_reset_stops_the_base_and_forgets_delayed_commands():
    sim = based(actuation_delay=0.1, time_constant=(0.2, 0.2, 0.2))
    sim.advance(0.0)
    sim.command((0.5, 0.0, 0.0), 0.0)
    sim.advance(0.5)
    sim.command((0.3, 0.0, 0.0), 0.5)  # still in the delay at the reset
    assert sim.velocity[0] > 0.3
    sim.reset(now=0.55)
    np.testing.assert_array_equal(sim.velocity, [0.0, 0.0, 0.0])
    sim.advance(1.0)
    np.testing.assert_array_equal(sim.pose, SC.start)


def test_new_dynamics_act_on_the_velocity_reached():
    sim = based(time_constant=(0.2, 0.2, 0.2))
    sim.advance(0.0)
    sim.command((0.5, 0.0, 0.0), 0.0)
    sim.advance(0.2)
    v = sim.velocity[0]
    sim.configure(dataclasses.replace(sim.config, base=BaseDynamics()))
    np.testing.assert_array_equal(sim.velocity[0], v)  # no jump on configure
    sim.advance(0.21)
    assert sim.velocity[0] == 0.5


def test_a_noisy_base_told_to_stand_still_stands_still():
    for tau in (0.0, 0.15):
        sim = make(SimConfig(cmd_timeout=0.5, base=BaseDynamics(time_constant=(tau,) * 3,
                                                                velocity_noise=(0.05, 0.05, 0.1))))
        sim.advance(0.0)
        sim.command((0.3, 0.0, 0.2), 0.0)  # y is not driven: no noise on it
        trace = velocities(sim, 0.5)
        assert np.std([v[0] for _, v in trace[20:]]) > 0.01
        assert all(v[1] == 0.0 for _, v in trace)
        velocities(sim, 3.0)  # timed out at 0.5 s; the deviation has decayed through the lag
        still = sim.pose.copy()
        velocities(sim, 4.0)
        assert np.abs(sim.pose - still).max() < 1e-6 and np.abs(sim.velocity).max() < 1e-6
# --- camera realism ---------------------------------------------------------------------------
BARREL = Lens(SC.camera.K, 640, 480, 'plumb_bob', [-0.28, 0.07, 0.0, 0.0, 0.0])
LENSES = {
    'plumb_bob': BARREL,
    'rational_polynomial': Lens(SC.camera.K, 640, 480, 'rational_polynomial',
                                [-0.3, 0.1, 0.001, -0.001, 0.0, 0.02, 0.0, 0.0]),
    'equidistant': Lens(SC.camera.K, 640, 480, 'equidistant', [0.05, -0.02, 0.0, 0.0]),
}
UNIFORM = np.full((60, 80, 3), 200, np.uint8)
WALL_POSE = (2.0, 2.0, math.pi / 4)  # 4.2 m from the wall, facing it: wall in every pixel


def dot_centre(img):
    g = img.astype(float) if img.ndim == 2 else img.astype(float).mean(axis=2)
    ys, xs = np.nonzero(g > 0)
    w = g[ys, xs]
    return np.array([np.sum(xs * w), np.sum(ys * w)]) / w.sum()


@pytest.mark.parametrize('name', list(LENSES))
def test_distorted_render_puts_points_where_the_lens_model_does(name):
    lens = LENSES[name]
    # Dots near the image corners and edges (strongest distortion) and near the centre.
    rng = np.random.default_rng(5)
    checked = 0
    for tu, tv in [(20, 20), (140, 20), (80, 60), (20, 100), (140, 100), (60, 40)]:
        tex = np.zeros((120, 160, 3), np.uint8)
        tex[tv:tv + 3, tu:tu + 3] = 255
        pose = np.array(SC.start) + rng.uniform(-0.3, 0.3, 3) * [1, 1, 0.1]
        ideal = Simulator(SC, tex).render(pose, mono=True)
        inside = ideal[2:-2, 2:-2].sum() == ideal.sum()
        if not ideal.any() or not inside:
            continue  # the dot must be wholly inside the pinhole view
        expected = lens.distort_points(dot_centre(ideal)[None])[0]
        got = Simulator(SC, tex, lens=lens).render(pose, mono=True)
        # Within 0.25 px: the dot is a few pixels wide and distortion bends its shape a little.
        assert np.linalg.norm(dot_centre(got) - expected) < 0.25, (name, tu, tv)
        checked += 1
    assert checked >= 4


def test_barrel_distortion_sees_beyond_the_pinhole_view():
    # The distorted image's corners look outside the pinhole image: the canvas renders them.
    sim = Simulator(SC, UNIFORM, lens=BARREL)
    img = sim.render(WALL_POSE, mono=True)
    assert img.shape == (480, 640)
    assert img[0, 0] == 200 and img[-1, -1] == 200 and img[0, -1] == 200
    corner = BARREL.undistort_points([[0.0, 0.0]])[0]
    assert corner[0] < -10 and corner[1] < -10  # really outside the 640x480 pinhole image
    assert sim.goal_image().shape == (480, 640, 3)
    with pytest.raises(ValueError, match='lens K'):
        Simulator(SMALL, TEXTURE, lens=BARREL)


def test_pinhole_lens_and_zero_effects_keep_todays_images():
    plain = make()
    same = Simulator(SC, TEXTURE, SimConfig(), lens=Lens(SC.camera.K, 640, 480))
    for pose in (SC.start, SC.goal):
        np.testing.assert_array_equal(same.render(pose), plain.renderer.render(pose))
        np.testing.assert_array_equal(same.capture(1.0, mono=True).image, plain.capture(1.0, mono=True).image)


def test_blur_is_a_gaussian_of_the_set_sigma():
    sim = make(SimConfig(blur_sigma=1.2), SMALL)
    ideal = sim.renderer.render(SMALL.start)
    np.testing.assert_array_equal(sim.capture(0.0).image, cv2.GaussianBlur(ideal, (0, 0), 1.2))
    goal = sim.renderer.render(SMALL.goal)
    np.testing.assert_array_equal(sim.goal_image(), cv2.GaussianBlur(goal, (0, 0), 1.2))
    # It really smooths: less gradient energy than the ideal image.
    assert np.abs(np.diff(sim.capture(0.0).image.astype(int), axis=1)).mean() < \
        0.8 * np.abs(np.diff(ideal.astype(int), axis=1)).mean()


def test_vignetting_darkens_the_corners_by_the_set_fraction():
    sim = Simulator(SMALL, UNIFORM, SimConfig(vignetting=0.4))
    sim.reset(WALL_POSE)
    img = sim.capture(0.0, mono=True).image.astype(float)
    cam = SMALL.camera
    assert img[int(round(cam.cy)), int(round(cam.cx))] == pytest.approx(200, abs=1)
    # The farthest corner from the principal point: 1 - 0.4.
    assert min(img[0, 0], img[0, -1], img[-1, 0], img[-1, -1]) == pytest.approx(200 * 0.6, abs=1.5)
    # Monotone in the distance from the principal point along the middle row.
    row = img[int(round(cam.cy)), int(round(cam.cx)):]
    assert np.all(np.diff(row) <= 1)
    # An optical effect: in the goal image too.
    assert sim.render(WALL_POSE, mono=True)[0, 0] == img[0, 0] and sim.goal_image(mono=True)[0, 0] < 125


def test_exposure_drifts_slowly_with_the_set_amplitudes():
    sim = Simulator(SMALL, UNIFORM, SimConfig(exposure_gain=0.2, exposure_offset=10.0, exposure_period=8.0))
    sim.reset(WALL_POSE)
    ts = np.arange(0.0, 40.0, 1.0 / 30.0)
    levels = np.array([float(sim.capture(t, mono=True).image[60, 80]) for t in ts])
    for t, level in zip(ts[::50], levels[::50], strict=True):
        gain, offset = sim.exposure(t)
        assert level == pytest.approx(np.clip(200 * gain + offset, 0, 255), abs=0.5)
    # The gain swings +-20 %, the offset +-10 levels: from about 150 to 250 over the run.
    assert levels.max() > 235 and levels.min() < 165
    # Slow: consecutive frames at 30 Hz differ by at most a few grey levels.
    assert np.abs(np.diff(levels)).max() <= 4
    # Not in the goal image (a reference taken once, noise-free).
    np.testing.assert_array_equal(sim.goal_image(mono=True), Simulator(SMALL, UNIFORM).goal_image(mono=True))


@pytest.mark.parametrize('field,value', [('blur_sigma', -1.0), ('vignetting', 1.5), ('exposure_gain', 1.0),
                                         ('exposure_offset', float('nan')), ('exposure_period', 0.0)])
def test_bad_realism_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        SimConfig(**{field: value})


def test_the_mounted_camera_renders_the_mounted_view():
    mount = CameraMount(0.2, 0.0, 0.3, 0.0, 0.12, 0.0)
    sim = Simulator(SC, TEXTURE, mount=mount)
    rot, c = sim.renderer.camera_pose(SC.goal)
    np.testing.assert_array_equal(sim.goal_image(), sim.renderer.render_camera(rot, c))
    assert not np.array_equal(sim.goal_image(), make().goal_image())
