"""The package builds with colcon and installs what `ros2 run dhc_ros ...` looks up."""

import ast
import os
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
EXECUTABLES = ['controller_node', 'sim_node', 'tracker_node']
# Top-level module -> its rosdep key (ROS packages are their own key); None: PyPI only (no
# rosdep key that installs without pip on Noble), so a tool or test requirement, never a robot's.
ROSDEP_KEYS = {
    'ament_index_python': 'ament_index_python', 'builtin_interfaces': 'builtin_interfaces',
    'diagnostic_msgs': 'diagnostic_msgs', 'geometry_msgs': 'geometry_msgs', 'nav_msgs': 'nav_msgs',
    'rcl_interfaces': 'rcl_interfaces', 'rclpy': 'rclpy', 'sensor_msgs': 'sensor_msgs',
    'std_msgs': 'std_msgs', 'std_srvs': 'std_srvs', 'launch': 'launch', 'launch_ros': 'launch_ros',
    'visualization_msgs': 'visualization_msgs', 'tf2_msgs': 'tf2_msgs', 'lifecycle_msgs': 'lifecycle_msgs',
    'cv2': 'python3-opencv', 'numpy': 'python3-numpy', 'skimage': 'python3-skimage', 'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib', 'psutil': 'python3-psutil', 'tqdm': 'python3-tqdm',
    'hypothesis': 'python3-hypothesis', 'pytest': 'python3-pytest',
    'rosbags': None, 'dask': None, 'distributed': None, 'mcap': None, 'mcap_ros2': None,
}
# The layers a robot runs (docs/layout.md) and the launch files: package.xml's exec_depend.
ROBOT = ('dhc_ros/core', 'dhc_ros/msgs', 'dhc_ros/params', 'dhc_ros/behavior', 'dhc_ros/nodes', 'launch')
# PyPI distribution of a module, where the names differ.
DISTRIBUTION = {'cv2': 'opencv-python-headless', 'skimage': 'scikit-image', 'yaml': 'PyYAML',
                'mcap_ros2': 'mcap-ros2-support'}


def requirement_names(name: str) -> set[str]:
    """Distribution names in a requirements file, with the files it includes (-r)."""
    names = set()
    for line in (ROOT / name).read_text().splitlines():
        line = line.split('#')[0].strip()
        if line.startswith('-r '):
            names |= requirement_names(line[3:].strip())
        elif line:
            names.add(line.split('==')[0].strip().lower())
    return names


def third_party_imports(folder: Path) -> dict[str, str]:
    """Top-level modules imported under folder that are neither stdlib nor the project's own."""
    local = {'dhc_ros'} | {p.stem for p in (ROOT / 'test').rglob('*.py')}
    found = {}
    for path in sorted(folder.rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top not in sys.stdlib_module_names and top not in local:
                    found.setdefault(top, str(path.relative_to(ROOT)))
    return found


def package_xml_depends() -> dict[str, set[str]]:
    root = ET.parse(ROOT / 'package.xml').getroot()
    kinds = ('depend', 'exec_depend', 'test_depend')
    return {k: {e.text.strip() for e in root.findall(k)} for k in kinds}


@pytest.mark.parametrize('folder', ROBOT)
def test_what_a_robot_runs_needs_only_package_xml_exec_depends(folder):
    declared = package_xml_depends()['exec_depend']
    imports = third_party_imports(ROOT / folder)
    unknown = {m: where for m, where in imports.items() if m not in ROSDEP_KEYS}
    assert not unknown, f'imports without a rosdep key (add to ROSDEP_KEYS and package.xml): {unknown}'
    pypi_only = {m: where for m, where in imports.items() if ROSDEP_KEYS[m] is None}
    assert not pypi_only, f'the nodes must not need PyPI-only packages (tools only): {pypi_only}'
    missing = {m: (ROSDEP_KEYS[m], where) for m, where in imports.items() if ROSDEP_KEYS[m] not in declared}
    assert not missing, f'package.xml lacks <exec_depend> for {missing}'


@pytest.mark.parametrize('folder, requirements', [('dhc_ros', 'requirements-tools.txt'),
                                                  ('test', 'requirements-dev.txt')])
def test_every_other_import_is_in_the_requirements_of_the_tools_or_the_tests(folder, requirements):
    pinned = requirement_names(requirements) | {'ros-jazzy-rclpy', 'ros-jazzy-common-interfaces'}
    robot = {m for f in ROBOT for m in third_party_imports(ROOT / f)}
    others = {m: w for m, w in third_party_imports(ROOT / folder).items() if m not in robot}
    unknown = {m: w for m, w in others.items() if m not in ROSDEP_KEYS}
    assert not unknown, f'imports without an entry in ROSDEP_KEYS: {unknown}'
    ros = {m for m, key in ROSDEP_KEYS.items() if key == m}  # message packages: from the ROS wheels
    missing = {m: w for m, w in others.items()
               if m not in ros and DISTRIBUTION.get(m, m).lower() not in pinned}
    assert not missing, f'{requirements} lacks {missing}'


def test_no_rosdep_key_installs_with_pip():
    # Under PEP 668 (Ubuntu Noble's externally managed Python), rosdep install fails on pip keys.
    deps = package_xml_depends()
    pip_keys = sorted(k for kind in deps.values() for k in kind if k.endswith('-pip'))
    assert not pip_keys, f'pip keys in package.xml: {pip_keys}'


def test_pytest_plugins_of_the_test_run_are_test_depends():
    # pytest.ini passes --timeout (pytest-timeout); no test imports it.
    assert '--timeout' in (ROOT / 'pytest.ini').read_text()
    assert 'python3-pytest-timeout' in package_xml_depends()['test_depend']


@pytest.fixture(scope='module')
def install_space(tmp_path_factory):
    ws = tmp_path_factory.mktemp('ws')
    # Exactly the files git tracks, as a user's clone would have them.
    files = subprocess.run(['git', 'ls-files'], cwd=ROOT, check=True, capture_output=True, text=True)
    for rel in files.stdout.split():
        if not (ROOT / rel).exists():
            continue  # deleted in the work tree, not yet committed
        dst = ws / 'src' / 'dhc_ros' / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dst)
    colcon = VENV_BIN / 'colcon'
    proc = subprocess.run([str(colcon), 'build', '--base-paths', 'src', '--build-base', 'build',
                           '--install-base', 'install'], cwd=ws, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws / 'install'


def ros_env(install: Path) -> dict:
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = str(install / 'dhc_ros')
    site = next((install / 'dhc_ros' / 'lib').glob('python3*/site-packages'))
    env['PYTHONPATH'] = os.pathsep.join([str(site), env.get('PYTHONPATH', '')])
    return env


def test_ament_index_finds_the_executables(install_space):
    code = ('from ament_index_python.packages import get_package_prefix, get_package_share_directory;'
            'print(get_package_prefix("dhc_ros")); print(get_package_share_directory("dhc_ros"))')
    out = subprocess.run([sys.executable, '-c', code], env=ros_env(install_space), check=True,
                         capture_output=True, text=True).stdout.split()
    prefix, share = Path(out[0]), Path(out[1])
    assert prefix == install_space / 'dhc_ros'
    assert (share / 'package.xml').is_file()
    for name in ('controller.yaml', 'sim.yaml', 'tracker.yaml', 'fastdds_large_images.xml',
                 'fastdds_robot_link.xml'):
        assert (share / 'config' / name).is_file(), name
    assert (share / 'config' / 'experiments' / 'p20_estimate.yaml').is_file()  # --vehicle's inputs
    for exe in EXECUTABLES:
        path = prefix / 'lib' / 'dhc_ros' / exe  # what `ros2 run dhc_ros EXE` executes
        if exe != 'controller_node' and not path.exists():
            continue  # arrives with its issue
        assert path.is_file() and os.access(path, os.X_OK), path


def test_installed_controller_node_starts_with_its_params_file(install_space):
    prefix = install_space / 'dhc_ros'
    exe = prefix / 'lib' / 'dhc_ros' / 'controller_node'
    params = prefix / 'share' / 'dhc_ros' / 'config' / 'controller.yaml'
    proc = subprocess.Popen([str(exe), '--ros-args', '--params-file', str(params)],
                            env=ros_env(install_space), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        deadline = time.monotonic() + 20.0
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if 'ready:' in line:
                break
        assert any('ready:' in ln for ln in lines), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_bad_parameter_at_start_exits_non_zero_naming_it(install_space):
    exe = install_space / 'dhc_ros' / 'lib' / 'dhc_ros' / 'controller_node'
    proc = subprocess.run([str(exe), '--ros-args', '-p', 'd:=-1.0'], env=ros_env(install_space),
                          capture_output=True, text=True, timeout=20)
    assert proc.returncode != 0
    assert 'controller_node: cannot start' in proc.stderr and 'Parameter d out of range' in proc.stderr


def test_venv_has_the_executables_on_path():
    for exe in ['controller_node', 'dhc']:
        assert (VENV_BIN / exe).exists(), exe


def test_dhc_help_describes_every_subcommand():
    from dhc_ros.cli.main import COMMANDS
    out = subprocess.run([str(VENV_BIN / 'dhc'), '--help'], capture_output=True, text=True, check=True).stdout
    for name in COMMANDS:
        assert name in out
        sub = subprocess.run([str(VENV_BIN / 'dhc'), name, '--help'], capture_output=True, text=True)
        assert sub.returncode == 0 and 'usage: dhc ' + name in sub.stdout
