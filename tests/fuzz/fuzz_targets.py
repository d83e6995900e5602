"""Coverage-guided fuzzing with atheris (libFuzzer) of the profile extraction and the
controller core: whatever bytes come in, no exception escapes, no invalid geometry is
reported as valid, and no command leaves its bounds or rate limits.

    python tests/fuzz/fuzz_targets.py profile -runs=100000 -seed=1
    python tests/fuzz/fuzz_targets.py controller -runs=15000 -seed=1

An invariant violation raises, which atheris reports as a crash (exit status != 0) with the
input that caused it. `tests/test_fuzz_atheris.py` runs both with a fixed seed in CI.
"""
import math
import sys
import warnings

import atheris

import numpy as np

# only our packages are instrumented: instrumenting numpy and what it pulls in took most
# of the run's minutes and added edges that say nothing about our code
with atheris.instrument_imports(include=['waam_controller', 'waam_scanner']):
    from waam_controller.core.qp import ControllerConfig
    from waam_controller.core.strategies import make_strategy, TickContext
    from waam_scanner.core import extract_geometry, Geometry, INVALID_REASONS

SPECIALS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-4, 0.012)
CFG = ControllerConfig().validate()
U_MIN, U_MAX, DU_MAX = (np.asarray(x) for x in (CFG.u_min, CFG.u_max, CFG.du_max))


def _floats(fdp, n):
    """n floats: raw doubles, specials, or values near a plausible scale."""
    out = np.empty(n)
    for i in range(n):
        kind = fdp.ConsumeIntInRange(0, 3)
        if kind == 0:
            out[i] = fdp.ConsumeRegularFloat() if fdp.remaining_bytes() else 0.0
        elif kind == 1:
            out[i] = SPECIALS[fdp.ConsumeIntInRange(0, len(SPECIALS) - 1)]
        elif kind == 2:
            out[i] = fdp.ConsumeFloatInRange(-0.02, 0.02)
        else:
            out[i] = fdp.ConsumeProbability() * 1e-3
    return out


def profile_one_input(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    n = fdp.ConsumeIntInRange(0, 400)
    m = n if fdp.ConsumeBool() else fdp.ConsumeIntInRange(0, 400)
    if fdp.ConsumeBool():
        # a plausible wall (so the valid path is reached) with corrupted points
        y = np.linspace(-0.012, 0.012, n)
        top, w = fdp.ConsumeFloatInRange(0.0, 0.05), fdp.ConsumeFloatInRange(0.0, 0.01)
        z = np.where(np.abs(y) < w / 2, top, top - 0.004)
        for _ in range(fdp.ConsumeIntInRange(0, 20)):
            if n:
                z[fdp.ConsumeIntInRange(0, n - 1)] = _floats(fdp, 1)[0]
        if fdp.ConsumeBool() and n:
            y = y[np.argsort(_floats(fdp, n))]
    else:
        y, z = _floats(fdp, n), _floats(fdp, m)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        g = extract_geometry(y, z)
    if not isinstance(g, Geometry):
        raise AssertionError('not a Geometry: %r' % (g,))
    if g.valid:
        if not (math.isfinite(g.top_height) and abs(g.top_height) <= 1.0
                and math.isfinite(g.width) and g.width > 0.0 and math.isfinite(g.center)):
            raise AssertionError('invalid geometry reported as valid: %r' % (g,))
    elif g.reason not in INVALID_REASONS or not math.isnan(g.top_height):
        raise AssertionError('bad invalid geometry: %r' % (g,))


def controller_one_input(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    name = ('baseline', 'rnn', 'rnn_adaptive')[fdp.ConsumeIntInRange(0, 2)]
    strat = make_strategy(name, CFG)
    prev = np.array(strat.reset_layer(CFG.u_nominal), dtype=float)
    for k in range(fdp.ConsumeIntInRange(1, 30)):
        u_prev = prev if fdp.ConsumeProbability() > 0.1 else _floats(fdp, 2)
        pred = None
        if fdp.ConsumeProbability() > 0.1:
            ybar = np.asarray(CFG.target) + _floats(fdp, 2)
            jac = (np.array([[-0.016, 0.0025], [-0.042, 0.0029]]) * (1 + _floats(fdp, 4))
                   .reshape(2, 2)) if fdp.ConsumeBool() else _floats(fdp, 4).reshape(2, 2)
            pred = (ybar, jac)
        y_t = np.asarray(CFG.target) + (_floats(fdp, 2) if fdp.ConsumeBool() else 0.0)
        ctx = TickContext(u_prev=u_prev, y_target=y_t, prediction=pred,
                          prediction_age_s=fdp.ConsumeFloatInRange(0.0, 1.0),
                          now=0.1 * k, model_available=fdp.ConsumeProbability() > 0.05)
        out = strat.step(ctx)
        u = np.asarray(out.u, dtype=float)
        if not (np.all(np.isfinite(u)) and np.all(u >= U_MIN - 1e-12)
                and np.all(u <= U_MAX + 1e-12)):
            raise AssertionError('command out of bounds: %r' % (u,))
        if np.any(np.abs(u - prev) > DU_MAX + 1e-12):
            raise AssertionError('command %r breaks the rate limit from %r' % (u, prev))
        prev = u


TARGETS = {'profile': profile_one_input, 'controller': controller_one_input}

if __name__ == '__main__':
    target = TARGETS[sys.argv[1]]
    atheris.Setup([sys.argv[0]] + sys.argv[2:], target)
    atheris.Fuzz()
