"""Campaign programs and the in-process campaign (core.campaign), no ROS."""
import numpy as np

from waam_tools.core.campaign import campaign, program_input, run_in_process


def test_in_process_campaign_follows_the_programs_and_records_the_laid_bead():
    walls = campaign(n_levels=3, n_layers=2, seed=4)[1:]     # VPD 13.9 and 7.1
    seqs = run_in_process(walls, dwell=5.0, seed=0)
    fills = []
    assert [(q.build, q.layer, q.direction) for q in seqs] == [
        (w.build_id, i, 1 if i % 2 == 0 else -1) for w in walls for i in range(2)]
    for w in walls:
        for q in (q for q in seqs if q.build == w.build_id):
            length = 0.110
            fn = program_input(w.layers[q.layer], q.direction, length)
            # period k is commanded at the position period k-1 ended (the layer's start
            # end for k = 0)
            start = 0.0 if q.direction > 0 else length
            s_cmd = np.concatenate([[start], q.s[:-1]])
            expect = np.array([fn(s) for s in s_cmd])
            np.testing.assert_allclose(q.u, expect, rtol=0, atol=1e-12)
            assert np.ptp(q.u[:, 0]) > 1e-3          # the program moves v_T in the layer
            assert np.all(np.isfinite(q.y))
            # the bead is there, and its cross-section dh * w is the wire laid per
            # distance: proportional to v_W / v_T, whatever the wall
            assert 0.3e-3 < np.median(q.y[:, 0]) < 4e-3
            assert 2e-3 < np.median(q.y[:, 1]) < 12e-3
            inner = slice(5, len(q) - 5)
            fills.append(np.mean(q.y[inner, 0] * q.y[inner, 1])
                         / np.mean(q.u[inner, 1] / q.u[inner, 0]))
    assert max(fills) < 1.1 * min(fills), fills
    again = run_in_process(walls, dwell=5.0, seed=0)
    assert all(a.equals(b) for a, b in zip(seqs, again))          # deterministic
    other = run_in_process(walls, dwell=5.0, seed=1)
    assert not np.allclose(other[0].y, seqs[0].y)                 # the seed is used


def test_later_layers_of_a_tall_wall_run_hotter():
    """What the tall walls are for: with 45 s dwell a layer of the same program lays a
    wider bead the more layers are under it (the heat builds up)."""
    w = campaign(n_levels=21, n_layers=12, seed=1)[10]
    seqs = run_in_process([w], dwell=45.0, seed=0)
    widths = [np.median(q.y[:, 1] / np.sqrt(q.u[:, 1] / q.u[:, 0])) for q in seqs]
    assert np.mean(widths[-3:]) > 1.05 * np.mean(widths[:3]), widths
