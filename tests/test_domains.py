"""next_domain_id: a pytest run never takes a ROS domain that another run holds."""
import fcntl
import os

import pytest

import conftest


def test_a_domain_another_run_holds_is_skipped():
    os.makedirs(conftest._LOCKS, exist_ok=True)
    free, others = None, {}
    try:
        for d in range(1, 101):         # "another run" holds every free domain but one
            f = open(os.path.join(conftest._LOCKS, '%d.lock' % d), 'w')
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()               # held already (by this run's last domains)
                continue
            if free is None:
                free = d
                f.close()
            else:
                others[d] = f
        assert free is not None
        # the one left free, unless a run beside this one took it first (then the next
        # that frees up): never one this "other run" holds
        got = conftest.next_domain_id()
        assert got not in others and 1 <= got <= 100
    finally:
        for f in others.values():
            f.close()


def test_no_free_domain_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(fcntl, 'flock', lambda *a: (_ for _ in ()).throw(OSError('held')))
    with pytest.raises(RuntimeError, match='no free ROS domain'):
        conftest.next_domain_id(wait_s=0.2)
