"""Bring-up of the node graph as separate processes (what the launch file does on a stock
ROS 2 install, for machines without `ros2 launch`). No rclpy here: plain subprocesses.

Each node runs its installed console script (`lib/<package>/<executable>`) with the YAML
parameters installed in `share/<package>/config/`, the same files the launch file uses.

`default_graph(power_source='fronius')`: the Fronius driver (`fronius_power_source`, in
lockstep on sim time) and the protocol-level fake (`fronius_fake`, on the loopback) take
the place of the simulated power source and wire feed driver; cell_sim
(`external_power_source`) feeds the plant with the feed the driver reads from the fake.
"""
from dataclasses import dataclass, field
import functools
import os
import re
import signal
import socket
import subprocess
import time
from typing import Dict, List, Optional

from ament_index_python.packages import get_package_prefix, get_package_share_directory


@dataclass
class NodeSpec:
    package: str
    executable: str
    params: List[str] = field(default_factory=list)  # config file names in share/<pkg>/config
    extra: List[str] = field(default_factory=list)   # extra --ros-args
    args: List[str] = field(default_factory=list)    # arguments before --ros-args

    @property
    def name(self) -> str:
        return self.executable


SIM_CELL = NodeSpec('waam_sim_hw', 'cell_sim', [
    'waam_sim_hw:cell_sim.yaml', 'waam_sim_hw:robot_streaming.yaml',
    'waam_sim_hw:wire_feed_driver.yaml', 'waam_sim_hw:power_source.yaml',
    'waam_scanner:line_scanner.yaml'])
PROCESSING = [
    NodeSpec('waam_scanner', 'profile_processor', ['waam_scanner:profile_processor.yaml']),
    NodeSpec('waam_model', 'rnn_prediction', ['waam_model:rnn_prediction.yaml']),
    NodeSpec('waam_model', 'model_adapter', ['waam_model:model_adapter.yaml']),
    NodeSpec('waam_controller', 'geometry_controller',
             ['waam_controller:geometry_controller.yaml']),
    NodeSpec('waam_controller', 'build_sequencer', ['waam_controller:build_sequencer.yaml']),
]
FRONIUS = NodeSpec('waam_sim_hw', 'fronius_power_source',
                   ['waam_sim_hw:fronius_power_source.yaml'])
POWER_SOURCES = ('sim', 'fronius')
RECORDER = NodeSpec('waam_controller', 'bag_recorder', ['waam_controller:bag_recorder.yaml'])
#: s, what Graph.stop gives the recorder after SIGINT before SIGKILL: it drains its backlog
#: for up to bag_recorder.DRAIN_MAX_S (8 s) first
RECORDER_STOP_S = 10.0
SEQUENCER = 'build_sequencer'
#: s, what Graph.stop gives the sequencer after SIGINT, before any other node is stopped:
#: a running build turns the arc off and aborts its goal with the reason within
#: build_sequencer.ABORT_DEADLINE_S (2 s), then stays RESULT_LINGER_S (4 s) for a lost result
SEQUENCER_STOP_S = 8.0
# Node names each process brings up (cell_sim composes the simulated hardware nodes).
NODE_NAMES = {
    'cell_sim': ['cell_sim', 'robot_streaming', 'wire_feed_driver', 'power_source',
                 'line_scanner'],
}


def default_graph(sim: bool = True, record: bool = False, power_source: str = 'sim',
                  fake_port: int = 0) -> List[NodeSpec]:
    """The node processes of a build; the recorder first, so it hears everything.
    `power_source` 'fronius': the fake on `fake_port` and the driver before the cell (see
    `fronius_overrides` for their parameters)."""
    if power_source not in POWER_SOURCES:
        raise ValueError('power source %r: one of %s' % (power_source, ', '.join(POWER_SOURCES)))
    hw = []
    if sim and power_source == 'fronius':
        hw = [NodeSpec('waam_sim_hw', 'fronius_fake', args=['--port', str(fake_port)]), FRONIUS]
    return ([RECORDER] if record else []) + hw + ([SIM_CELL] if sim else []) + list(PROCESSING)


def fronius_overrides(port: int, control_rate: float = 10.0) -> Dict[str, Dict[str, object]]:
    """Parameters of the simulated cell run with the Fronius driver and its fake on
    127.0.0.1:`port`: the driver on sim time in lockstep, a command in force one control
    period of wall time (the fake's feeder runs on wall time: each period of its feed is one
    of the plant's), the cell taking arc and feed from it. The fake shares the machine
    with the whole graph: the driver's reply and arc timeouts, and the cell's wait for a
    boundary, allow for a loaded one (a real unit keeps the YAML's)."""
    return {'fronius_power_source': {'host': '127.0.0.1', 'port': int(port),
                                     'use_sim_time': True, 'lockstep': True,
                                     'lockstep_window': 1.0 / control_rate,
                                     'poll_period': 0.01, 'response_timeout': 2.0,
                                     'arc_timeout': 5.0},
            'cell_sim': {'external_power_source': True, 'lockstep_timeout': 5.0}}


def bringup_overrides(run_dir: str, sim: bool = True, seed: int = 0,
                      real_time_factor: float = 0.0, model: str = '',
                      bag: Optional[str] = None, storage: str = 'sqlite3',
                      split_bags: bool = False, fronius_port: int = 0
                      ) -> Dict[str, Dict[str, object]]:
    """What `waam bringup` (and the launch file) set over the YAML files, per node.

    The plant seed and pace; on the simulated cell the scanner taken reliably and a
    prediction timeout of 0.5 s and 1.5 s at period 0 of a layer, whose prediction comes
    with the layer start input (in lockstep the sim clock waits for the command, below
    cell_sim's lockstep_timeout of 2 s, so a loaded machine must not turn into missing
    predictions; a real cell keeps the YAML's 50 ms and 1 s); the model file; the fine-tuned versions and the resumable build state in the
    run folder; the recorder's bag (`bag` None: no recorder, '' : run_dir/bag); the Fronius
    driver and cell settings when `fronius_port` is given.
    """
    o: Dict[str, Dict[str, object]] = {
        'cell_sim': {'seed': int(seed), 'real_time_factor': float(real_time_factor)}}
    if sim:
        o['profile_processor'] = {'reliable_input': True}
        o['geometry_controller'] = {'prediction_timeout': 0.5, 'first_prediction_timeout': 1.5}
    if model:
        o['rnn_prediction'] = {'model_path': model}
        o['model_adapter'] = {'model_path': model}
    o.setdefault('model_adapter', {})['version_dir'] = os.path.join(run_dir, 'models')
    o['build_sequencer'] = {'state_file': os.path.join(run_dir, 'sequencer_state.json')}
    if bag is not None:
        o['bag_recorder'] = {'bag_path': bag or os.path.join(run_dir, 'bag'),
                             'storage': storage, 'split_by_build': bool(split_bags)}
    if fronius_port:
        for node, values in fronius_overrides(fronius_port).items():
            o.setdefault(node, {}).update(values)
    return o


def describe_overrides(overrides: Dict[str, Dict[str, object]]) -> str:
    """One line naming every value set over the YAML files."""
    return 'parameters set over the YAML files: %s' % '; '.join(
        '%s: %s' % (node, ', '.join('%s=%s' % kv for kv in sorted(values.items())))
        for node, values in sorted(overrides.items()))


def bringup_graph(run_dir: str, params_dir: Optional[str] = None, namespace: str = '',
                  sim: bool = True, power_source: str = 'sim', seed: int = 0,
                  real_time_factor: float = 0.0, model: str = '', bag: Optional[str] = None,
                  storage: str = 'sqlite3', split_bags: bool = False,
                  env: Optional[dict] = None) -> 'Graph':
    """The graph of `waam bringup` and of `waam_sim.launch.py`, not started: the node set,
    the YAML files (`params_dir` replacing installed ones by name), the overrides of
    `bringup_overrides`, the namespace; logs in run_dir/logs."""
    if power_source not in POWER_SOURCES:
        raise ValueError('power source %r: one of %s' % (power_source, ', '.join(POWER_SOURCES)))
    if power_source != 'sim' and not sim:
        raise ValueError('power source %r runs its fake with the simulated cell' % power_source)
    port = free_port() if power_source == 'fronius' else 0
    run_dir = os.path.abspath(run_dir)
    overrides = bringup_overrides(run_dir, sim=sim, seed=seed,
                                  real_time_factor=real_time_factor, model=model, bag=bag,
                                  storage=storage, split_bags=split_bags, fronius_port=port)
    return Graph(default_graph(sim=sim, record=bag is not None, power_source=power_source,
                               fake_port=port),
                 os.path.join(run_dir, 'logs'), env, override_dir=params_dir,
                 overrides=overrides, namespace=namespace)


#: The arguments of `waam_sim.launch.py`: `waam bringup`'s options, by the same names
#: (name: (default, description)).
LAUNCH_ARGUMENTS = {
    'sim': ('true', 'start the simulated cell (false: real drivers provide the topics; '
                    'waam bringup --no-sim)'),
    'power_source': ('sim', 'sim, or fronius: the Fronius driver and its fake on the '
                            'loopback feed the simulated plant'),
    'params_dir': ('', 'folder of YAML files that replace the installed ones by name'),
    'namespace': ('', 'ROS namespace of every node and of the sim clock'),
    'seed': ('0', 'plant seed'),
    'real_time_factor': ('0.0', 'sim seconds per wall second between layers (0: as fast '
                                'as possible)'),
    'model': ('', 'model file for prediction and adaptation ("": the installed one)'),
    'out': ('', 'run folder: logs, parameter overrides, fine-tuned versions, build state '
                '(default runs/bringup-<time>)'),
    'domain_id': ('', 'ROS_DOMAIN_ID of the graph ("": the environment\'s)'),
}


def launch_graph(values: Dict[str, str]) -> 'Graph':
    """The graph of `waam_sim.launch.py` for its arguments (strings, as the launch file
    gets them; missing ones take LAUNCH_ARGUMENTS' defaults): the same as `waam bringup`
    with the same options. ValueError names a bad argument and its allowed values."""
    unknown = sorted(set(values) - set(LAUNCH_ARGUMENTS))
    if unknown:
        raise ValueError('unknown launch arguments %s; allowed: %s'
                         % (unknown, ', '.join(LAUNCH_ARGUMENTS)))
    v = {k: str(values.get(k, d)).strip() for k, (d, _) in LAUNCH_ARGUMENTS.items()}

    def number(name, kind, lo, hi):
        try:
            x = kind(v[name])
        except ValueError:
            x = None
        if x is None or not (lo <= x <= hi):   # NaN fails both
            raise ValueError('launch argument %s:=%r is invalid; allowed: a number in '
                             '[%g, %g]' % (name, v[name], lo, hi))
        return x
    if v['sim'].lower() not in ('true', 'false'):
        raise ValueError("launch argument sim:=%r is invalid; allowed: true, false" % v['sim'])
    if v['params_dir'] and not os.path.isdir(v['params_dir']):
        raise ValueError('launch argument params_dir:=%r is not a folder' % v['params_dir'])
    if v['domain_id']:
        number('domain_id', int, 0, 232)
    run_dir = v['out'] or os.path.join(
        'runs', 'bringup-%s' % time.strftime('%Y%m%d-%H%M%S'))
    os.makedirs(run_dir, exist_ok=True)
    env = dict(os.environ)
    if v['domain_id']:
        env['ROS_DOMAIN_ID'] = v['domain_id']
    return bringup_graph(run_dir, params_dir=v['params_dir'] or None,
                         namespace=check_namespace(v['namespace']),
                         sim=v['sim'].lower() == 'true', power_source=v['power_source'],
                         seed=number('seed', int, 0, 2 ** 31 - 1),
                         real_time_factor=number('real_time_factor', float, 0.0, 1e6),
                         model=v['model'], env=env)


def free_port(host: str = '127.0.0.1') -> int:
    """A TCP port nobody listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def executable_path(package: str, executable: str) -> str:
    return os.path.join(get_package_prefix(package), 'lib', package, executable)


def node_command(spec: NodeSpec) -> List[str]:
    """The installed executable of the node."""
    return [executable_path(spec.package, spec.executable)]


def config_path(ref: str, override_dir: Optional[str] = None) -> str:
    """'pkg:file.yaml' -> the installed file, or the same name in `override_dir`."""
    package, _, name = ref.partition(':')
    if override_dir and os.path.exists(os.path.join(override_dir, name)):
        return os.path.join(override_dir, name)
    return os.path.join(get_package_share_directory(package), 'config', name)


def read_node_params(path: str) -> Dict[str, object]:
    """The ros__parameters of the (first) node in a parameter file."""
    import yaml
    with open(path) as f:
        doc = yaml.safe_load(f)
    return dict(doc[next(iter(doc))]['ros__parameters'])


def write_overrides(path: str, node: str, values: Dict[str, object]) -> str:
    """Write a one-node parameter file (a later --params-file wins over the defaults)."""
    import yaml
    with open(path, 'w') as f:
        yaml.safe_dump({'/**/' + node: {'ros__parameters': dict(values)}}, f)
    return path


NAMESPACE = re.compile(r'^(/[A-Za-z_][A-Za-z0-9_]*)+$')


def check_namespace(namespace: str) -> str:
    """'' (none) or an absolute ROS namespace ('cellA' -> '/cellA'); ValueError otherwise."""
    if not namespace:
        return ''
    ns = '/' + namespace.strip('/')
    if not NAMESPACE.match(ns):
        raise ValueError('namespace %r is invalid; allowed: names of letters, digits and '
                         'underscores, not starting with a digit, separated by "/"'
                         % (namespace,))
    return ns


def namespace_remaps(namespace: str) -> List[str]:
    """--ros-args rules that put a node under `namespace`: every relative name follows it,
    and so does the sim clock, so that two simulated cells share a ROS domain."""
    ns = check_namespace(namespace)
    return ['-r', '__ns:=%s' % ns, '-r', '/clock:=%s/clock' % ns] if ns else []


def command(spec: NodeSpec, override_dir: Optional[str] = None,
            override_files: Optional[List[str]] = None, namespace: str = '') -> List[str]:
    cmd = node_command(spec) + list(spec.args) + ['--ros-args']
    for ref in spec.params:
        cmd += ['--params-file', config_path(ref, override_dir)]
    for path in override_files or []:
        cmd += ['--params-file', path]
    return cmd + namespace_remaps(namespace) + list(spec.extra)


def _die_with_parent(parent: int) -> None:
    """In the child before exec: SIGTERM it when the process that started it dies, however
    it dies (SIGKILL included), so no node outlives the `waam` job that started it."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:   # the parent died before the line above
        os._exit(1)


class Graph:
    """Starts the node processes, waits until each says 'ready', stops them on request."""

    def __init__(self, specs: List[NodeSpec], log_dir: str, env: Optional[dict] = None,
                 override_dir: Optional[str] = None,
                 overrides: Optional[Dict[str, Dict[str, object]]] = None,
                 namespace: str = ''):
        """`overrides`: {node name: {parameter: value}}, applied over the YAML files;
        `namespace`: every node under it (see `namespace_remaps`)."""
        self.specs = specs
        self.namespace = check_namespace(namespace)
        self.log_dir = log_dir
        self.env = dict(os.environ if env is None else env)
        self.override_dir = override_dir
        self.overrides = overrides or {}
        self.procs: Dict[str, subprocess.Popen] = {}
        os.makedirs(log_dir, exist_ok=True)

    def log_path(self, name: str) -> str:
        return os.path.join(self.log_dir, name + '.log')

    def start(self) -> None:
        for spec in self.specs:
            # a rerun into the same folder keeps the earlier run's log as <name>.log.N
            path = self.log_path(spec.name)
            if os.path.exists(path):
                n = 1
                while os.path.exists('%s.%d' % (path, n)):
                    n += 1
                os.replace(path, '%s.%d' % (path, n))
            self._spawn(spec, 'w')

    def command_of(self, spec: NodeSpec) -> List[str]:
        """The command line of one process, its override files written into the log folder
        (logs/<node>.params.yaml)."""
        files = [write_overrides(os.path.join(self.log_dir, '%s.params.yaml' % node), node,
                                 self.overrides[node])
                 for node in NODE_NAMES.get(spec.name, [spec.name]) if node in self.overrides]
        return command(spec, self.override_dir, files, self.namespace)

    def commands(self) -> Dict[str, List[str]]:
        """{process name: command line} of every process, in start order (what the launch
        file runs)."""
        return {spec.name: self.command_of(spec) for spec in self.specs}

    def _spawn(self, spec: NodeSpec, mode: str) -> None:
        cmd = self.command_of(spec)
        log = open(self.log_path(spec.name), mode)
        self.procs[spec.name] = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True,
            preexec_fn=functools.partial(_die_with_parent, os.getpid()))
        log.close()

    def kill(self, name: str, sig=signal.SIGKILL) -> int:
        """Kill one node process abruptly (fault injection); returns its exit status."""
        proc = self.procs[name]
        os.killpg(proc.pid, sig)
        return proc.wait(10.0)

    def restart(self, name: str, timeout: float = 60.0) -> None:
        """Start a killed node process again (its log continues) and wait until ready."""
        spec = next(s for s in self.specs if s.name == name)
        with open(self.log_path(name), 'a') as f:
            f.write('\n--- restarted ---\n')
        self._spawn(spec, 'a')
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if ']: ready' in self.read_log(name).rsplit('--- restarted ---', 1)[-1]:
                return
            if self.procs[name].poll() is not None:
                raise RuntimeError('%s exited again: %s' % (name, self.read_log(name)[-2000:]))
            time.sleep(0.05)
        raise RuntimeError('%s not ready after restart' % name)

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Block until every process logged 'ready'; raise RuntimeError naming the laggards."""
        end = time.monotonic() + timeout
        waiting = set(self.procs)
        while waiting and time.monotonic() < end:
            for name in list(waiting):
                proc = self.procs[name]
                text = self.read_log(name)
                if proc.poll() is not None:
                    raise RuntimeError('%s exited with status %s during start-up:\n%s'
                                       % (name, proc.returncode, text[-2000:]))
                if '] ready' in text or ': ready' in text:
                    waiting.discard(name)
            time.sleep(0.05)
        if waiting:
            raise RuntimeError('not ready after %.0f s: %s' % (timeout, ', '.join(sorted(waiting))))

    def read_log(self, name: str) -> str:
        try:
            with open(self.log_path(name)) as f:
                return f.read()
        except OSError:
            return ''

    def exited(self) -> Dict[str, int]:
        """The processes that have ended, whatever their status: {name: exit status}."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def failed(self) -> Dict[str, int]:
        return {n: p.returncode for n, p in self.procs.items()
                if p.poll() is not None and p.returncode != 0}

    def stop(self, timeout: float = 5.0, build_ended: bool = False) -> Dict[str, int]:
        """SIGINT every process, wait, SIGKILL what is left; return the exit statuses.

        In three steps: the sequencer first, alone (SEQUENCER_STOP_S): a running build turns
        the arc off and its goal ends with the reason while the cell is still there to
        answer; then the other nodes (`timeout`); the recorder last, once the others have
        ended, so that what they published before the stop is in its queues and goes into
        the bag. With `build_ended` (the caller has the result of every goal it sent: no
        build runs) the sequencer stops with the other nodes."""
        last = [RECORDER.name] if RECORDER.name in self.procs else []
        head = [SEQUENCER] if SEQUENCER in self.procs and not build_ended else []
        middle = [n for n in self.procs if n not in last and n not in head]
        end = time.monotonic()
        for names in (head, middle, last):
            if names is head:
                end = time.monotonic() + SEQUENCER_STOP_S
            elif names is middle:
                end = time.monotonic() + timeout
            else:   # its backlog written (bag_recorder.DRAIN_MAX_S, 8 s)
                end = max(end, time.monotonic() + RECORDER_STOP_S)
            for name in names:
                proc = self.procs[name]
                if proc.poll() is None:
                    try:
                        os.killpg(proc.pid, signal.SIGINT)
                    except ProcessLookupError:
                        pass
            for name in names:
                proc = self.procs[name]
                try:
                    proc.wait(max(0.0, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
        return {n: p.returncode for n, p in self.procs.items()}
