"""hybridgran.io.figures.render: a run's figures drawn side by side give what drawing them in turn gives."""

import pytest

from hybridgran.io.figures import render, stacked_panels


def _map(path, n):
    fig, axes, cax = stacked_panels(n)
    for k, ax in enumerate(axes):
        im = ax.imshow([[k, k + 1], [k + 2, k + 3]], vmin=0, vmax=n + 3)
    fig.colorbar(im, cax=cax)
    fig.savefig(path, dpi=40)
    return path


def test_render_returns_the_jobs_results_in_order_and_writes_each_file(tmp_path):
    paths = [tmp_path / f"map{n}.png" for n in (1, 2, 3)]
    jobs = [lambda p=p, n=n: _map(p, n) for n, p in zip((1, 2, 3), paths)]
    assert render(jobs) == paths
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_raises_the_error_of_a_failing_job():
    def broken():
        raise ValueError("no frames to draw")

    with pytest.raises(ValueError, match="no frames to draw"):
        render([lambda: 1, broken])


def test_render_of_one_job_runs_it_here():
    here = []
    assert render([lambda: here.append(1) or "done"]) == ["done"]
    assert here == [1]
