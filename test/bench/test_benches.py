"""`dhc bench NAME --json FILE`: each benchmark runs (shortened) and writes the figures it documents.

Times are not checked here (they are the benchmarks' own output, and this machine's speed
varies); what is checked is that each command completes, writes its JSON atomically where it
was told, and that the figures are consistent with what was run. Each runs as a child process:
the benchmarks pin themselves to one core and set OpenCV's thread count for their process.
"""

import json
import shutil
import subprocess
import sys

import pytest

from dhc_ros.harness import netns


def bench(tmp_path, *args, timeout=180):
    out = tmp_path / 'figures' / f'{args[0]}.json'  # a folder that does not exist yet
    proc = subprocess.run([sys.executable, '-m', 'dhc_ros.cli.main', 'bench', *args, '--json', str(out)],
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    figures = json.loads(out.read_text())
    assert figures == json.loads(proc.stdout)  # printed and written alike
    assert not [p for p in out.parent.iterdir() if p.name.startswith('.bench-')]
    assert figures['machine']['cpus'] >= 1
    return figures


def test_bag(tmp_path):
    f = bench(tmp_path, 'bag', '--seconds', '0.3')
    assert f['frames'] == f['tracked'] == 9 and f['bag_seconds'] == pytest.approx(0.3)
    assert f['process_fps'] == pytest.approx(f['frames'] / f['wall_s'], rel=0.01)
    assert f['realtime_factor'] == pytest.approx(f['process_fps'] / 30.0, rel=0.01)
    assert f['opencv_threads'] == 1 and f['target_realtime_factor'] == 10.0
    for key in ('tracker_ms', 'other_ms', 'plots_s', 'open_s', 'close_s'):
        assert f[key] > 0, key
    # The parts add up to the whole: tracker per frame, everything else per frame.
    assert (f['tracker_ms'] + f['other_ms']) * f['frames'] / 1e3 == pytest.approx(f['wall_s'], rel=0.02)
    assert f['plots_s'] + f['open_s'] + f['close_s'] < f['wall_s']


def test_controller(tmp_path):
    f = bench(tmp_path, 'controller', '--homographies', '50', '--repeats', '3')
    assert f['homographies'] == 50 and f['direct_us'] > 0 and f['decomposition_us'] > 0
    assert f['ratio'] == pytest.approx(f['decomposition_us'] / f['direct_us'], rel=0.01)


def test_tracker(tmp_path):
    f = bench(tmp_path, 'tracker', '--frames', '40', '--detections', '4', '--repeats', '1',
              '--node-frames', '20', '--hd-frames', '30', timeout=300)
    assert f['lost_frames'] == 0 and f['detection_frames'] == 4 and f['image_size'] == '640x480'
    assert 0 < f['tracking_ms'] < f['detection_ms']
    assert f['ratio'] == pytest.approx(f['detection_ms'] / f['tracking_ms'], rel=0.01)
    # The same frames at the camera rate: a CPU time per frame, its share of a core at 30 Hz
    # (the mean, so not exactly the median's), and its ratio to the back-to-back time.
    assert f['tracking_paced_cpu_ms'] > 0 and f['tracking_paced_cpu_percent'] > 0
    assert f['paced_over_back_to_back'] == pytest.approx(f['tracking_paced_cpu_ms'] / f['tracking_cpu_ms'],
                                                         rel=0.02)
    # 720p JPEG, decoding included, beside the per-frame detect-and-match peer.
    assert f['hd_frames'] == 30 and f['lost_720p'] == 0 and f['detection_720p_jpeg_frames'] == 4
    # Decoding is part of each frame's time. (Tracking against detection is a figure, not a
    # structure: with 4 detection frames on a loaded machine their medians may cross.)
    assert 0 < f['decode_720p_jpeg_ms'] < f['tracking_720p_jpeg_ms'] and f['detection_720p_jpeg_ms'] > 0
    assert f['per_frame_720p_jpeg_frames'] == f['peer_720p_jpeg_frames'] == 30
    speed = f['peer_720p_jpeg_ms'] / f['per_frame_720p_jpeg_ms']
    assert f['peer_speed_ratio'] == pytest.approx(speed, rel=0.01)
    assert f['h_error_ratio'] == pytest.approx(f['h_error_720p_median'] / f['peer_h_error_720p_median'],
                                               rel=0.02)
    assert len(f['loadavg']) == 2 and f['targets']['tracking_720p_jpeg_ms'] == 6.0
    assert f['node_frames_sent'] == 20 and f['node_frames_processed'] > 0 and f['peak_rss_mb'] > 0


def test_sim(tmp_path):
    f = bench(tmp_path, 'sim', '--frames', '10', '--repeats', '1', '--seconds', '1')
    assert f['render_frames'] == 10 and f['render_ms'] > 0 and f['render_ms_mono8'] > 0
    assert f['cpu_percent_30hz'] == f['node_mono8']['cpu_percent'] > 0
    for node in ('node_mono8', 'node_bgr8', 'node_bgr8_large_images_profile'):
        assert f[node]['frames_received_hz'] > 0 and f[node]['cpu_percent'] > 0, node


def test_loop(tmp_path):
    f = bench(tmp_path, 'loop', '--frames', '300', '--warmup', '1',
              '--cases', 'mono8_640x480', 'jpeg_1280x720', '--case-frames', '90', '--case-runs', '1',
              '--tracker-param', 'status_every_frame:=true', '--floor', timeout=500)
    assert f['frames'] == 300 and f['frames_with_command'] > 0.9 * f['frames']
    assert 0 < f['latency_ms_p50'] <= f['latency_ms_p99'] <= f['latency_ms_max']
    assert set(f['cpu_percent']) == {'sim_node', 'tracker_node', 'controller_node'}
    assert f['cpu_percent_total'] == pytest.approx(sum(f['cpu_percent'].values()), abs=0.2)
    # The camera-client cases: frames counted at the camera, CPU of the two vision nodes alone.
    assert set(f['cases']) == {'mono8_640x480', 'jpeg_1280x720'}
    for name, case in f['cases'].items():
        (run,) = case['runs']
        assert run['frames_sent'] == 90 and run['homography_fraction'] > 0.9
        assert set(run['cpu_percent']) == {'tracker_node', 'controller_node'}
        assert 0 < run['latency_ms_p50'] <= run['latency_ms_p99']
        assert case['range']['cpu_percent_total'] == [run['cpu_percent_total']] * 2
        assert case['targets']['cpu_percent_total'] == (15.0 if name.startswith('jpeg') else 10.0)
        assert isinstance(case['met'], bool)
        # The floor: the same stream through relays that only receive and send; the same counts,
        # no latency (no tracker/status), and less CPU than the nodes that do the work.
        (relay,) = case['floor']['runs']
        assert relay['nodes'] == 'relay' and run['nodes'] == 'dhc'
        assert relay['frames_sent'] == 90 and relay['homography_fraction'] > 0.9
        assert relay['latency_ms_p50'] != relay['latency_ms_p50']  # NaN
        assert 0 < relay['cpu_percent_total'] < run['cpu_percent_total']
        assert case['floor']['range']['cpu_percent_total'] == [relay['cpu_percent_total']] * 2
    assert f['case_settings'] == {'executor': 'events', 'tracker_params': {'status_every_frame': True},
                                  'frames': 90, 'runs': 1, 'floor': True}


@pytest.mark.parametrize('item, words', [
    ('status_every_frame', 'expected NAME:=VALUE'), ('no_such:=1', "no parameter 'no_such'"),
    ('process_width:=-5', 'process_width')])
def test_loop_refuses_a_bad_tracker_param_naming_it(item, words):
    from dhc_ros.bench.loop_bench import _tracker_params

    with pytest.raises(ValueError, match=words):
        _tracker_params([item])


@pytest.mark.slow
@pytest.mark.skipif(netns.unavailable_reason() is not None or shutil.which('nft') is None,
                    reason='needs root, ip netns and nft (see test/test_two_hosts.py)')
def test_link(tmp_path):
    f = bench(tmp_path, 'link', '--cut', '1', '--runs', '1', timeout=240)
    (run,) = f['runs']
    assert f['all_reached'] is run['reached'] is True and run['cut_s'] == 1.0 and run['firewall']
    assert f['range']['image_rate_hz'] == [run['image_rate_hz']] * 2 and run['image_rate_hz'] > 0


def test_link_refuses_a_cut_out_of_range(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'dhc_ros.cli.main', 'bench', 'link', '--cut', '0.1',
                           '--json', str(tmp_path / 'f.json')], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and '--cut must be within 0.5..60 s, got 0.1' in proc.stderr
    assert not (tmp_path / 'f.json').exists()
