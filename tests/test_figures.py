"""A run's figures: every PNG is written, its labels need no mathtext, detected intervals are exact."""

from __future__ import annotations

import numpy as np

from quadsim.output import figures


def small_log(T: int = 400, n: int = 3) -> dict[str, np.ndarray]:
    """A synthetic log of ``n`` quadrotors over 2 s with every field the figures read."""
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 2.0, T)
    p = np.cumsum(rng.normal(size=(T, n, 3)), axis=0) * 0.01
    flags = np.zeros((T, n, 4))
    flags[T // 2 :, 0, 0] = 1.0
    return {
        "t": t,
        "p": p,
        "p_ref": p + 0.1,
        "leader": np.concatenate([p[:, 0], np.zeros((T, 3))], axis=1),
        "observer_error": rng.normal(size=(T, n, 6)) * np.exp(-5 * t)[:, None, None],
        "rotor_cmd": 2.5 + rng.normal(size=(T, n, 4)) * 0.1,
        "effectiveness": np.ones((T, n, 4)),
        "effectiveness_estimate": np.ones((T, n, 4)),
        "fault_detected": flags,
    }


def test_intervals_hold_each_flagged_sample_until_the_next():
    t = np.arange(6.0)
    assert figures._intervals(t, np.array([0, 1, 1, 0, 0, 1], bool)) == [(1.0, 3.0), (5.0, 5.0)]
    assert figures._intervals(t, np.ones(6, bool)) == [(0.0, 5.0)]
    assert figures._intervals(t, np.zeros(6, bool)) == []


def test_write_run_figures_writes_five_pngs_in_plain_unicode(tmp_path, monkeypatch):
    """Every figure is written, and no text of any of them is mathtext (``$...$``), whose parser is slow to build."""
    from matplotlib.text import Text

    texts = []
    real_save = figures.save

    def keep(fig, path):
        texts.extend(t.get_text() for t in fig.findobj(Text))
        return real_save(fig, path)

    monkeypatch.setattr(figures, "save", keep)
    paths = figures.write_run_figures(small_log(), tmp_path, [1.0], "realloc", [(1, 1, 0.1, 1.0)], (0.0, 1000.0))
    names = ["effectiveness", "fig1_observer_errors", "fig2_trajectories_3d", "fig3_position_errors", "rotor_commands"]
    assert sorted(p.name for p in paths) == [f"{n}.png" for n in names]
    assert all(p.stat().st_size > 10_000 for p in paths)
    assert "quad 1\nρ̂" in texts and "x: p̂ − p [m]" in texts and "x error [m]" in texts
    assert not any("$" in t for t in texts)
