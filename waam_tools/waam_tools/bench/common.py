"""Shared parts of `waam bench`: the section names, the run state, statistics and formatting.

:class:`Bench` holds the settings of one run, the model every section uses and the list of
checks (every figure with its target); :func:`stats` summarises per-sample times (s);
:func:`machine_info` describes the machine for the report. The sections themselves live in
the modules named after them (see :mod:`waam_tools.bench`).
"""
import datetime
import math
import os
import platform
import time

import numpy as np

SECTIONS = ('inference', 'tick', 'e2e', 'sim', 'training', 'memory', 'fronius')
TITLES = {
    'inference': '1. Single-step inference',
    'tick': '2. Control tick in process',
    'e2e': '3. End to end over DDS',
    'sim': '4. Simulation throughput',
    'training': '5. Training and fine-tuning',
    'memory': '6. Memory and torch imports',
    'fronius': '7. Fronius driver: command to register',
}
FULL_BUDGET_S = 570.0
QUICK_BUDGET_S = 55.0
PERIOD = 0.1


# ------------------------------------------------------------------------------ helpers
def stats(samples) -> dict:
    """``{n, mean, sd, min, p50, p99, max}`` of a list of numbers (NaN when empty)."""
    a = np.asarray([x for x in samples if x is not None and math.isfinite(x)], dtype=float)
    if a.size == 0:
        nan = float('nan')
        return {'n': 0, 'mean': nan, 'sd': nan, 'min': nan, 'p50': nan, 'p99': nan,
                'max': nan}
    return {'n': int(a.size), 'mean': float(a.mean()), 'sd': float(a.std()),
            'min': float(a.min()), 'p50': float(np.percentile(a, 50)),
            'p99': float(np.percentile(a, 99)), 'max': float(a.max())}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def _ms(x, digits=3) -> str:
    return 'n/a' if x is None or not math.isfinite(x) else '%.*f' % (digits, 1e3 * x)


def _us(x, digits=1) -> str:
    return 'n/a' if x is None or not math.isfinite(x) else '%.*f' % (digits, 1e6 * x)


def _num(x, digits=1) -> str:
    return 'n/a' if x is None or not math.isfinite(x) else '%.*f' % (digits, x)


def _mb(x) -> str:
    return 'n/a' if x is None else '%.1f' % (x / 1e6)


def _word(ok) -> str:
    return 'PASS' if ok else 'MISS'


def _stat_row(s):
    return '%s | %s | %s' % (_ms(s['mean'], 4), _ms(s['p50'], 4), _ms(s['p99'], 4))


def _shown(c) -> str:
    v, u = c['value'], c['unit']
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return 'n/a'
    if u == 's' and v < 1.0:
        return '%s ms' % _ms(v)
    if u == 's':
        return '%.2f s' % v
    if u == 'x':
        return '%.1fx' % v
    if u == 'B':
        return '%s MB' % _mb(v)
    return '%.4g %s' % (v, u)


def _yaml_params(ref: str) -> dict:
    """ros__parameters of the installed YAML file 'pkg:file.yaml' (first node in it)."""
    from waam_tools.graph import config_path, read_node_params
    return read_node_params(config_path(ref))


def controller_config():
    """ControllerConfig built from the installed geometry_controller.yaml, as the node does."""
    from waam_controller.core.qp import ControllerConfig
    return ControllerConfig.from_node_params(
        _yaml_params('waam_controller:geometry_controller.yaml')).validate()


def machine_info() -> dict:
    import osqp
    import psutil
    import torch
    cpu = ''
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                key, _, val = line.partition(':')
                if key.strip() in ('model name', 'Model', 'Hardware', 'cpu model'):
                    cpu = val.strip()
                    break
    except OSError:
        pass
    try:
        from importlib.metadata import version
        osqp_v = version('osqp')
    except Exception:  # noqa: B902
        osqp_v = getattr(osqp, '__version__', '?')
    try:
        avail = len(os.sched_getaffinity(0))
    except AttributeError:
        avail = os.cpu_count()
    return {
        'cpu_model': cpu or platform.processor() or '?',
        'cores_logical': os.cpu_count(),
        'cores_physical': psutil.cpu_count(logical=False),
        'cores_available': avail,
        'ram_bytes': int(psutil.virtual_memory().total),
        'python': platform.python_version(),
        'torch': torch.__version__,
        'numpy': np.__version__,
        'osqp': osqp_v,
        'psutil': psutil.__version__,
        'ros_distro': os.environ.get('ROS_DISTRO') or 'jazzy',
        'rmw': os.environ.get('RMW_IMPLEMENTATION', ''),
        'platform': platform.platform(),
        'date': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
        'loadavg_start': list(os.getloadavg()),
        'torch_threads_default': torch.get_num_threads(),
        'commit': code_commit(),
    }


def code_commit() -> str:
    """The git commit of the code that runs ('+modified' when the checkout has changes to
    tracked files), or '' outside a git checkout."""
    import subprocess
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        rev = subprocess.run(['git', '-C', here, 'rev-parse', 'HEAD'], capture_output=True,
                             text=True, timeout=30)
        if rev.returncode != 0:
            return ''
        dirty = subprocess.run(['git', '-C', here, 'status', '--porcelain',
                                '--untracked-files=no'], capture_output=True, text=True,
                               timeout=30)
        return rev.stdout.strip() + ('+modified' if dirty.stdout.strip() else '')
    except (OSError, subprocess.SubprocessError):
        return ''


class Bench:
    """State of one benchmark run: settings, the model, results and the checks."""

    def __init__(self, out: str, quick: bool, domain_id: int, train_epochs=None):
        self.out = out
        self.quick = quick
        self.domain_id = domain_id
        self.train_epochs = train_epochs
        self.t0 = time.monotonic()
        self.budget = QUICK_BUDGET_S if quick else FULL_BUDGET_S
        self.checks = []
        self._model = None
        self.model_info = None
        # e2e and memory use domain_id, the `waam build` subprocesses the next one.
        self.build_domain_id = domain_id + 1 if domain_id < 232 else domain_id - 1
        self.quick_graph = None  # quick: section 4's graph figure from section 6's run

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def check(self, section, name, value, unit, target, ok, shown=None):
        c = {'section': section, 'name': name, 'value': value, 'unit': unit,
             'target': target, 'pass': bool(ok)}
        c['shown'] = shown or _shown(c)
        self.checks.append(c)
        print('  %-56s %16s   target %-20s %s' % (name, c['shown'], target, _word(ok)),
              flush=True)

    def ros_node(self, name: str):
        """A node of this process in a context of its own on the bench's domain, with a
        single-threaded executor: (context, node, executor). The caller shuts the context
        down (rclpy.try_shutdown(context=...))."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=self.domain_id)
        try:
            node = rclpy.create_node(name, context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
        except Exception:
            rclpy.try_shutdown(context=ctx)
            raise
        return ctx, node, ex

    def ros_env(self, domain_id=None) -> dict:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id if domain_id is None else domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['PYTHONUNBUFFERED'] = '1'
        return env

    # ------------------------------------------------------------------------ model
    def model(self):
        """(ProcessModel, info): the shipped size-16 RNN, or a quick one trained here."""
        if self._model is not None:
            return self._model, self.model_info
        from waam_model.core.io import load_model, ModelFileError, save_model
        from waam_model.defaults import DEFAULT_RNN, resolve
        path = resolve('', DEFAULT_RNN)
        try:
            model, meta = load_model(path)
            self.model_info = {'path': path, 'source': 'shipped', 'structure': model.structure,
                               'size': model.size, 'note': 'shipped model %s' % path}
        except ModelFileError as err:
            import torch
            from waam_model.core.dataset import compute_normalisation, make_synthetic
            from waam_model.core.models import make_model
            from waam_model.core.training import train
            seqs = make_synthetic(n_seq=20, n_steps=150, seed=0)
            model = make_model('rnn', 16, compute_normalisation(seqs), seed=0)
            epochs = 30 if self.quick else 300
            threads = torch.get_num_threads()
            torch.set_num_threads(1)
            train(model, seqs, epochs=epochs, progress=False)
            torch.set_num_threads(threads)
            model.eval()
            stem = os.path.join(os.path.abspath(self.out), 'model', 'rnn16-bench')
            path = str(save_model(model, stem, {'metrics': {'epochs': epochs}}))
            model, _ = load_model(path)
            self.model_info = {
                'path': path, 'source': 'fallback', 'structure': 'rnn', 'size': 16,
                'note': ('shipped model missing (%s): a quick size-16 RNN was trained on '
                         'core.dataset.make_synthetic data (20 layers x 150 samples, %d epochs) '
                         'and used instead, saved as %s' % (err, epochs, path))}
        print('model: %s' % self.model_info['note'], flush=True)
        self._model = model
        return model, self.model_info
