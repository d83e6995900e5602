"""Fill any generated ROS message with random values of the right types (for round trips)."""
import random

from rosidl_parser.definition import (AbstractNestedType, AbstractSequence, Array,
                                      BasicType, BoundedString, NamespacedType,
                                      UnboundedString)

_INT = {'int8': (-128, 127), 'uint8': (0, 255), 'int16': (-2**15, 2**15 - 1),
        'uint16': (0, 2**16 - 1), 'int32': (-2**31, 2**31 - 1), 'uint32': (0, 2**32 - 1),
        'int64': (-2**63, 2**63 - 1), 'uint64': (0, 2**64 - 1), 'char': (0, 255),
        'byte': (0, 255), 'octet': (0, 255)}


def _value(t, rng):
    if isinstance(t, BasicType):
        name = t.typename
        if name == 'boolean':
            return rng.random() < 0.5
        if name in ('float', 'double'):
            v = rng.uniform(-1e3, 1e3)
            if name == 'float':
                import struct
                v = struct.unpack('f', struct.pack('f', v))[0]
            return v
        if name in ('byte', 'octet'):
            return bytes([rng.randint(0, 255)])
        lo, hi = _INT[name]
        return rng.randint(lo, hi)
    if isinstance(t, (UnboundedString, BoundedString)):
        n = rng.randint(0, 12)
        if isinstance(t, BoundedString):
            n = min(n, t.maximum_size)
        return ''.join(rng.choice('abcxyz_019 ') for _ in range(n))
    if isinstance(t, NamespacedType):
        import importlib
        mod = importlib.import_module('.'.join(t.namespaces))
        msg = getattr(mod, t.name)()
        fill(msg, rng)
        return msg
    raise TypeError('unsupported type %r' % t)


def fill(msg, rng=None):
    """Set every field of `msg` to a random value; returns msg."""
    rng = rng or random.Random(0)
    for name, t in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES):
        if isinstance(t, AbstractNestedType):
            if isinstance(t, Array):
                n = t.size
            else:
                n = rng.randint(0, 5)
                if isinstance(t, AbstractSequence) and hasattr(t, 'maximum_size'):
                    n = min(n, t.maximum_size)
            values = [_value(t.value_type, rng) for _ in range(n)]
            if isinstance(t.value_type, BasicType) and t.value_type.typename in ('byte', 'octet'):
                values = [v for v in values]
            setattr(msg, name, values)
        else:
            setattr(msg, name, _value(t, rng))
    return msg
