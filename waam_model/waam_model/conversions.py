"""LayerRecord -> dataset Sequence (the one place the model package reads messages)."""
import numpy as np

from waam_model.core.dataset import Sequence


def record_to_sequence(msg, build: str = 'online') -> Sequence:
    """waam_interfaces/LayerRecord -> Sequence (SI), samples without a finite input dropped.

    Raises:
        ValueError: the arrays differ in length.
    """
    fields = ('s', 'torch_speed', 'wire_feed_rate', 'layer_height', 'width')
    lengths = {f: len(getattr(msg, f)) for f in fields}
    if len(set(lengths.values())) > 1:
        raise ValueError('LayerRecord arrays differ in length (%s)'
                         % ', '.join('%s=%d' % kv for kv in lengths.items()))
    s = np.asarray(msg.s, dtype=float)
    u = np.column_stack([np.asarray(msg.torch_speed, float), np.asarray(msg.wire_feed_rate, float)])
    y = np.column_stack([np.asarray(msg.layer_height, float), np.asarray(msg.width, float)])
    keep = np.all(np.isfinite(u), axis=1) & np.isfinite(s)
    ctx = {}
    temp = np.asarray(msg.temperature, dtype=float).reshape(-1)
    if temp.shape == s.shape and np.any(np.isfinite(temp)):
        ctx['temperature'] = temp[keep]
    return Sequence(build=build, layer=int(msg.stats.layer), direction=int(msg.stats.direction),
                    s=s[keep], u=u[keep], y=y[keep], context=ctx)
