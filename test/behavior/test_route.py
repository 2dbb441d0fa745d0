"""behavior.route: a route folder written by hand or by write_route loads; every bad field is named."""

import numpy as np
import pytest
import yaml

from dhc_ros.behavior.route import ROUTE_FORMAT, RouteKey, load_route, write_route

RNG = np.random.default_rng(5)
IMG = RNG.integers(0, 256, (48, 64), dtype=np.uint8)
SIDE = ('image_width: 64\nimage_height: 48\ncamera_matrix: {rows: 3, cols: 3, data: '
        '[50.0, 0.0, 31.5, 0.0, 50.0, 23.5, 0.0, 0.0, 1.0]}\n')


def hand_written(tmp_path, **changes):
    """A two-key route folder written as another program would: PNGs and a route.yaml."""
    import cv2

    folder = tmp_path / 'route'
    folder.mkdir()
    for name in ('k0.png', 'k1.png'):
        assert cv2.imwrite(str(folder / name), IMG)
    (folder / 'k0.yaml').write_text(SIDE)
    key0 = {'image': 'k0.png', 'calibration': 'k0.yaml', 'pose': [0.0, 0.0, 0.0], 'n': [0.0, 0.0, 1.0],
            'd': 2.0, 'region': [[0, 0], [40, 0], [40, 47], [0, 47]]}
    key1 = {'image': 'k1.png', 'pose': [1.0, 0.0, 0.1], 'n': [0.6, 0.0, 0.8], 'd': 1.5}
    key0.update(changes)
    doc = {'format': ROUTE_FORMAT, 'frame_id': 'odom', 'keys': [key0, key1]}
    (folder / 'route.yaml').write_text(yaml.safe_dump(doc))
    return folder


def test_a_route_written_by_another_program_loads_with_its_keys_in_order(tmp_path):
    route = load_route(hand_written(tmp_path))
    assert route.frame_id == 'odom' and len(route.keys) == 2
    k0, k1 = route.keys
    assert k0.image == 'k0.png' and k0.calibration == 'k0.yaml' and k0.d == 2.0
    assert k1.n == pytest.approx((0.6, 0.0, 0.8)) and k1.region is None and k1.pose == (1.0, 0.0, 0.1)
    assert route.order() == [0, 1] and route.order(reverse=True) == [1, 0]
    np.testing.assert_array_equal(route.image(1), IMG)
    mask = route.region_mask(0, IMG.shape)
    assert mask[:, :41].all() and not mask[:, 41:].any()  # the polygon's columns 0..40
    assert route.region_mask(1, IMG.shape).all()


def test_write_route_round_trips_and_never_leaves_half_a_folder(tmp_path):
    keys = [RouteKey('a.png', (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 2.0, calibration='a.yaml'),
            RouteKey('b.png', (1.0, 2.0, -0.5), (0.0, 0.1, 0.995), 3.0, region=((0, 0), (63, 0), (0, 47)))]
    route = write_route(tmp_path / 'r', keys, {'a.png': IMG, 'b.png': IMG},
                        extra_files={'a.yaml': SIDE.encode()})
    assert route.keys[0] == keys[0] and route.keys[1].region == keys[1].region
    assert route.keys[1].n == pytest.approx(np.array(keys[1].n) / np.linalg.norm(keys[1].n))
    with pytest.raises(ValueError, match='exists already'):
        write_route(tmp_path / 'r', keys, {'a.png': IMG, 'b.png': IMG})
    with pytest.raises(ValueError, match=r"no image given for key file\(s\) \['b.png'\]"):
        write_route(tmp_path / 'r2', keys, {'a.png': IMG})
    bad = [RouteKey('a.png', (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), 2.0)]  # n3 < 0: refused on the check
    with pytest.raises(ValueError, match='n3 > 0'):
        write_route(tmp_path / 'r3', bad, {'a.png': IMG})
    assert sorted(p.name for p in tmp_path.iterdir()) == ['r']  # no r2, r3, no temporary folder


@pytest.mark.parametrize('change, words', [
    ({'image': 'nope.png'}, "key 0: image 'nope.png' does not exist"),
    ({'image': '../k1.png'}, 'must be a path inside the route folder'),
    ({'pose': [0.0, 0.0]}, r'pose \[x, y, yaw\] must be a list of 3 numbers'),
    ({'pose': [0.0, float('nan'), 0.0]}, 'finite numbers'),
    ({'n': [0.0, 0.0, 2.0]}, 'n must be a unit normal, its length is 2'),
    ({'n': [0.6, 0.0, -0.8]}, r'n must point toward the plane \(n3 > 0\)'),
    ({'d': 0.0}, r'd must be a distance in m > 0'),
    ({'d': True}, r'd must be a distance in m > 0'),
    ({'region': [[0, 0], [10, 0]]}, 'polygon of at least 3'),
    ({'region': [[0, 0], [100, 0], [0, 40]]}, r'region point 1 \(100, 0\) is outside the 64x48 image'),
    ({'region': [[0, 0], [10, 10], [20, 20]]}, 'no image area'),
    ({'calibration': 'k0.png'}, 'goal calibration file'),
    ({'colour': 'red'}, r"unknown field\(s\) \['colour'\]"),
])
def test_every_bad_key_field_is_named_with_the_file_and_the_key(tmp_path, change, words):
    folder = hand_written(tmp_path, **change)
    with pytest.raises(ValueError, match=words) as info:
        load_route(folder)
    assert str(info.value).startswith(f'{folder / "route.yaml"}: key 0: ')


def test_a_calibration_of_another_size_is_refused(tmp_path):
    folder = hand_written(tmp_path)
    (folder / 'k0.yaml').write_text(SIDE.replace('image_width: 64', 'image_width: 640'))
    with pytest.raises(ValueError, match="calibration 'k0.yaml' is for a 640x48 image but 'k0.png' is 64x48"):
        load_route(folder)


def test_a_calibration_written_for_another_image_is_refused(tmp_path):
    import hashlib

    folder = hand_written(tmp_path)
    digest = hashlib.sha256(b'another image').hexdigest()
    (folder / 'k0.yaml').write_text(SIDE + f'image_sha256: {digest}\n')
    with pytest.raises(ValueError, match="calibration 'k0.yaml' was written for another image than 'k0.png'"):
        load_route(folder)


@pytest.mark.parametrize('text, words', [
    (None, 'cannot be read'), ('[1, 2', 'not YAML'), ('- a\n', 'must be a mapping'),
    ('format: other/1\nkeys: []\n', "format must be 'dhc_ros.route/1'"),
    (f'format: {ROUTE_FORMAT}\nkeys: []\n', 'keys must be a non-empty list'),
    (f'format: {ROUTE_FORMAT}\nframe_id: ""\nkeys: [1]\n', 'frame_id must be a non-empty string'),
    (f'format: {ROUTE_FORMAT}\nkeys: [1]\n', 'key 0: must be a mapping'),
])
def test_a_bad_route_file_is_refused_naming_it(tmp_path, text, words):
    if text is not None:
        (tmp_path / 'route.yaml').write_text(text)
    with pytest.raises(ValueError, match=words):
        load_route(tmp_path)
