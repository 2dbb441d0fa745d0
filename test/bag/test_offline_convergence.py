"""dhc bag process with convergence_law scheduled: the supervisor runs the law the node would run."""

import csv
import json

import numpy as np
import yaml
from bag_helpers import dhc

from dhc_ros.bag.synth import write_sim_bag
from dhc_ros.core.convergence import law_command
from dhc_ros.params import controller_params
from dhc_ros.params.controller_params import ControllerSettings


def test_process_with_the_scheduled_law_gives_its_commands(tmp_path, capsys):
    bag = write_sim_bag(tmp_path / 'cam', 0.5, encoding='mono8')['path']
    ctl = tmp_path / 'controller.yaml'
    ctl.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'convergence_law': 'scheduled', 'convergence_gain_far': 4.0}}}))
    rc, _out, err = dhc(capsys, 'bag', 'process', bag, '--out', tmp_path / 'out', '--params', ctl,
                        '--no-plots')
    assert rc == 0, err
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['controller_parameters']['convergence_law'] == 'scheduled'
    s = ControllerSettings.from_parameters(dict(controller_params.TABLE.defaults(),
                                                convergence_law='scheduled', convergence_gain_far=4.0))
    with open(tmp_path / 'out' / 'results.csv') as f:
        rows = [r for r in csv.DictReader(f) if r['event'] == 'frame']
    assert rows
    faster = 0
    for row in rows:
        h = np.array([float(row[f'h{i}{j}']) for i in range(3) for j in range(3)]).reshape(3, 3)
        cmd = law_command('scheduled', h, s.law, s.camera_mount, s.convergence)
        assert (float(row['vx']), float(row['vy']), float(row['wz'])) == (cmd.vx, cmd.vy, cmd.wz)
        p = law_command('p', h, s.law, s.camera_mount)
        faster += abs(cmd.wz) > abs(p.wz)
    assert faster > 0  # far from the goal the scheduled law commands more than P
