"""World files: the format's refusals, the rectangle frame, and the shipped L-shaped route."""

import math
import textwrap

import cv2
import numpy as np
import pytest
import yaml

from dhc_ros.core.render import PlaneRenderer, WorldRenderer, load_texture
from dhc_ros.core.scenario import paper_scenario
from dhc_ros.core.world import (
    Floor,
    Rectangle,
    WorldFileError,
    load_world,
    paper_world,
    world_from_mapping,
)
from dhc_ros.params.package_files import config_file

SC = paper_scenario()
L_ROUTE = config_file('worlds/l_route.yaml')

GOOD = textwrap.dedent("""\
    version: 1
    description: two walls
    rectangles:
      - name: a
        position: [5.0, 0.0, 0.0]
        orientation: [0.0, 0.0, 3.141592653589793]
        size: [4.0, 3.0]
        image: astronaut
      - name: b
        position: [0.0, 5.0, 0.0]
        size: [4.0, 3.0]
        image: coffee
    floor: {image: gravel, z: -1.0, center: [1.0, 2.0], size: [10.0, 8.0]}
    route:
      - [0.0, 0.0, 0.0]
      - [1.0, 0.0, 0.5]
    """)


def write(tmp_path, text, name='w.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def edited(change):
    """GOOD with `change(data)` applied to its parsed form, as YAML text."""
    data = yaml.safe_load(GOOD)
    change(data)
    return yaml.safe_dump(data)


def test_a_good_file_loads_every_field(tmp_path):
    w = load_world(write(tmp_path, GOOD))
    assert [r.name for r in w.rectangles] == ['a', 'b']
    a, b = w.rectangles
    assert a.position == (5.0, 0.0, 0.0) and a.size == (4.0, 3.0) and a.image == 'astronaut'
    assert b.orientation == (0.0, 0.0, 0.0)  # the default
    assert w.floor == Floor('gravel', -1.0, (1.0, 2.0), (10.0, 8.0))
    assert w.route == ((0.0, 0.0, 0.0), (1.0, 0.0, 0.5))
    assert w.description == 'two walls' and w.source.endswith('w.yaml')
    rects = w.textured_rects()
    assert [r.name for r in rects] == ['a', 'b', 'floor']
    np.testing.assert_array_equal(rects[0].texture, load_texture('astronaut'))
    # Each image is loaded once and kept.
    assert rects[0].texture is w.textured_rects()[0].texture


def test_the_rectangle_frame():
    # [0, 0, yaw]: a vertical wall whose textured face looks toward yaw, its texture's columns
    # to the right of a viewer facing it and its up along world z.
    r = Rectangle('w', (0.0, 0.0, 0.0), (0.0, 0.0, 0.7), (1.0, 1.0), 'coffee').rotation()
    np.testing.assert_allclose(r[:, 0], [math.cos(0.7), math.sin(0.7), 0.0], atol=1e-12)
    viewer_forward = -r[:, 0]
    np.testing.assert_allclose(r[:, 1], np.cross(viewer_forward, [0.0, 0.0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(r[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
    # Roll, pitch and yaw compose as camera_mount's: Rz(yaw) Ry(pitch) Rx(roll).
    from dhc_ros.core.camera_mount import CameraMount

    np.testing.assert_allclose(Rectangle('w', (0.0,) * 3, (0.1, -0.2, 0.3), (1.0, 1.0), 'coffee').rotation(),
                               CameraMount(roll=0.1, pitch=-0.2, yaw=0.3).rotation_body(), atol=1e-12)
    # The floor faces up, its texture's columns along +y and its rows along +x.
    f = Floor('gravel', -1.0, (1.0, 2.0), (10.0, 8.0)).rectangle()
    rot = f.rotation()
    np.testing.assert_allclose(rot[:, 0], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(rot[:, 1], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(-rot[:, 2], [1.0, 0.0, 0.0], atol=1e-12)
    assert f.position == (1.0, 2.0, -1.0) and f.size == (8.0, 10.0)


def test_a_relative_image_path_is_relative_to_the_world_file(tmp_path):
    sub = tmp_path / 'pics'
    sub.mkdir()
    img = np.random.default_rng(3).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    cv2.imwrite(str(sub / 'wall.png'), img)
    path = write(tmp_path, edited(lambda d: d['rectangles'][1].update(image='pics/wall.png')))
    w = load_world(path)
    np.testing.assert_array_equal(w.textured_rects()[1].texture, img)


# Each bad field: (change to GOOD, what the message must name besides the file).
REFUSALS = {
    'size missing': (lambda d: d['rectangles'][1].pop('size'), ['rectangle 1 (b)', "'size'", 'missing']),
    'size negative': (lambda d: d['rectangles'][1].update(size=[4.0, -1.0]), ['rectangle 1 (b)', 'size']),
    'size zero': (lambda d: d['rectangles'][0].update(size=[0.0, 1.0]), ['rectangle 0 (a)', 'size']),
    'size three numbers': (lambda d: d['rectangles'][0].update(size=[1.0, 1.0, 1.0]),
                           ['rectangle 0 (a)', 'size']),
    'position nan': (lambda d: d['rectangles'][1].update(position=[0.0, float('nan'), 0.0]),
                     ['rectangle 1 (b)', 'position']),
    'position text': (lambda d: d['rectangles'][1].update(position='here'), ['rectangle 1 (b)', 'position']),
    'position missing': (lambda d: d['rectangles'][0].pop('position'), ['rectangle 0 (a)', "'position'"]),
    'orientation bool': (lambda d: d['rectangles'][0].update(orientation=[True, 0.0, 0.0]),
                         ['rectangle 0 (a)', 'orientation']),
    'orientation two numbers': (lambda d: d['rectangles'][0].update(orientation=[0.0, 1.0]),
                                ['rectangle 0 (a)', 'orientation']),
    'image empty': (lambda d: d['rectangles'][1].update(image=''), ['rectangle 1 (b)', 'image']),
    'image number': (lambda d: d['rectangles'][1].update(image=3), ['rectangle 1 (b)', 'image']),
    'image missing file': (lambda d: d['rectangles'][1].update(image='no_such.png'),
                           ['rectangle 1 (b)', 'image', 'no_such.png']),
    'unknown field': (lambda d: d['rectangles'][0].update(colour='red'), ['rectangle 0 (a)', "'colour'"]),
    'name twice': (lambda d: d['rectangles'][1].update(name='a'), ['rectangle 1 (a)', 'name', 'twice']),
    'name floor': (lambda d: d['rectangles'][1].update(name='floor'), ['rectangle 1 (floor)', 'name']),
    'name missing': (lambda d: d['rectangles'][1].pop('name'), ['rectangle 1 (unnamed)', "'name'"]),
    'name empty': (lambda d: d['rectangles'][1].update(name=' '), ['rectangle 1', 'name']),
    'rectangle not a mapping': (lambda d: d['rectangles'].append([1, 2]), ['rectangle 2', 'mapping']),
    'no rectangles': (lambda d: d.update(rectangles=[]), ['rectangles', 'non-empty']),
    'rectangles missing': (lambda d: d.pop('rectangles'), ["'rectangles'", 'missing']),
    'unknown top-level key': (lambda d: d.update(walls=[]), ["'walls'"]),
    'version 2': (lambda d: d.update(version=2), ['version']),
    'description a list': (lambda d: d.update(description=['x']), ['description']),
    'floor z missing': (lambda d: d['floor'].pop('z'), ['floor', "'z'"]),
    'floor size negative': (lambda d: d['floor'].update(size=[-1.0, 2.0]), ['floor', 'size']),
    'floor unknown field': (lambda d: d['floor'].update(yaw=1.0), ['floor', "'yaw'"]),
    'floor image missing file': (lambda d: d['floor'].update(image='nope.jpg'),
                                 ['floor', 'image', 'nope.jpg']),
    'route pose of two': (lambda d: d['route'].append([1.0, 2.0]), ['route[2]']),
    'route not a list': (lambda d: d.update(route=3), ['route']),
}


@pytest.mark.parametrize('case', list(REFUSALS))
def test_every_bad_field_is_refused_naming_file_rectangle_and_field(tmp_path, case):
    change, names = REFUSALS[case]
    path = write(tmp_path, edited(change), 'bad_world.yaml')
    with pytest.raises(WorldFileError) as e:
        load_world(path)
    message = str(e.value)
    assert str(path) in message, message
    for name in names:
        assert name in message, (name, message)


def test_files_that_are_not_worlds_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match='absent.yaml'):
        load_world(tmp_path / 'absent.yaml')
    with pytest.raises(WorldFileError, match='not valid YAML'):
        load_world(write(tmp_path, 'rectangles: [a, b\n', 'broken.yaml'))
    with pytest.raises(WorldFileError, match='top level'):
        load_world(write(tmp_path, '- 1\n- 2\n', 'list.yaml'))
    bad = tmp_path / 'bad.png'
    bad.write_bytes(b'not an image')
    with pytest.raises(WorldFileError, match=r'rectangle 0 \(a\): image.*bad.png'):
        load_world(write(tmp_path, edited(lambda d: d['rectangles'][0].update(image='bad.png')), 'b.yaml'))
    # A WorldFileError is a ValueError: a node refuses to start with it like with any bad parameter.
    assert issubclass(WorldFileError, ValueError)


def test_world_from_mapping_checks_without_a_file():
    w = world_from_mapping(yaml.safe_load(GOOD))
    assert w.source == '<world>' and len(w.surfaces()) == 3
    with pytest.raises(WorldFileError, match=r'<world>: rectangle 0 \(a\): size'):
        world_from_mapping(yaml.safe_load(edited(lambda d: d['rectangles'][0].update(size=[1.0]))))


def test_the_paper_world_is_the_paper_wall():
    w = paper_world(SC)
    (wall,) = w.textured_rects()
    r = PlaneRenderer(SC, wall.texture)
    corners = WorldRenderer([wall], SC.camera)._surfaces[0].corners
    np.testing.assert_allclose(corners, r.corners_w, atol=1e-9)


# --- the shipped L-shaped route --------------------------------------------------------------
def route_length(route):
    pts = np.asarray(route)
    return float(np.sum(np.hypot(*np.diff(pts[:, :2], axis=0).T)))


def test_the_l_route_world_is_an_l_shaped_corridor_of_textured_walls():
    w = load_world(L_ROUTE)
    rects = w.textured_rects()
    # At least three walls with different photos (seven here, each its own).
    images = {r.image for r in w.rectangles}
    assert len(images) >= 3 and len(images) == len(w.rectangles)
    digests = {r.texture.tobytes().__hash__() for r in rects}
    assert len(digests) == len(rects)
    # Every wall is vertical (its face normal horizontal) and stands on the floor level z = -1.
    for r in w.rectangles:
        assert abs(r.rotation()[2, 0]) < 1e-12
        assert r.position[2] - r.size[1] / 2 == pytest.approx(-1.0)
    # The route: at least 10 m, two straight legs at right angles, a 90 degree turn between.
    assert route_length(w.route) >= 10.0
    legs = np.diff(np.asarray(w.route)[:, :2], axis=0)
    legs = legs[np.linalg.norm(legs, axis=1) > 0]
    assert len(legs) == 2 and abs(legs[0] @ legs[1]) < 1e-9
    headings = [p[2] for p in w.route]
    assert max(headings) - min(headings) == pytest.approx(math.pi / 2)


def dense_route(route, step=0.25):
    """Poses every `step` metres (or radians) along the route."""
    out = []
    for a, b in zip(route[:-1], route[1:], strict=False):
        a, b = np.asarray(a), np.asarray(b)
        n = max(1, int(math.ceil(max(np.hypot(*(b - a)[:2]), abs(b[2] - a[2])) / step)))
        out += [a + (b - a) * k / n for k in range(n)]
    return out + [np.asarray(route[-1])]


def test_every_pose_on_the_l_route_sees_a_wall_ahead():
    w = load_world(L_ROUTE)
    r = WorldRenderer(w.textured_rects(), SC.camera)
    for pose in dense_route(w.route):
        cov = r.coverage(pose)
        # Most of the view is texture, and one wall alone fills a quarter of it at least.
        assert sum(cov.values()) > 0.5 and max(cov.values()) > 0.2, (pose, cov)
    # Ahead on leg 1 is the corner's far wall; ahead on leg 2, the route's end wall.
    assert max(r.coverage((3.0, 0.0, 0.0)).items(), key=lambda kv: kv[1])[0] == 'corner_far'
    assert max(r.coverage((6.0, 3.0, math.pi / 2)).items(), key=lambda kv: kv[1])[0] == 'route_end'
    assert r.coverage(w.route[-1])['route_end'] > 0.95


def test_the_walls_of_a_world_are_its_vertical_rectangles_on_the_ground():
    from dhc_ros.core.world import world_from_mapping

    world = world_from_mapping({'version': 1, 'rectangles': [
        {'name': 'ahead', 'position': [8.0, 0.0, 1.0], 'orientation': [0.0, 0.0, 3.141592653589793],
         'size': [4.0, 4.0], 'image': 'astronaut'},
        {'name': 'side', 'position': [3.0, -2.0, 1.0], 'orientation': [0.0, 0.0, 1.5707963267948966],
         'size': [10.0, 4.0], 'image': 'coffee'},
    ]})
    (a0, a1), (s0, s1) = world.walls()
    # A wall facing -x at x = 8 runs along y; one facing +y at y = -2 runs along x.
    assert sorted([a0, a1]) == [pytest.approx((8.0, -2.0)), pytest.approx((8.0, 2.0))]
    assert sorted([s0, s1]) == [pytest.approx((-2.0, -2.0)), pytest.approx((8.0, -2.0))]
