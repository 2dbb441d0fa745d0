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
from dhc_ros.core.vehicle import Limits, integrate_twist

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
