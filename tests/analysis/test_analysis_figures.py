"""Every figure writes a non-empty PNG of the stated size for 10 000-sample runs (thinned to
the extremes that show: `_extreme_indices`; what that costs is for benchmarks, not a test)."""
import struct

import numpy as np
import pytest
from analysis_synthetic_runs import make_run

from experiment_runner.analysis import figures

SAMPLES = 10_000


def png_size(path):
    header = path.read_bytes()[:24]
    assert header[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", header[16:24])


@pytest.fixture(scope="module")
def runs():
    return [("K1 = 40", make_run(SAMPLES)), ("K1 = 32", make_run(SAMPLES, damping=0.5, seed=1)),
            ("open loop", make_run(SAMPLES, with_reference=False, seed=2))]


@pytest.mark.parametrize("plot", [
    figures.plot_centroid, figures.plot_angles, figures.plot_phase_portraits,
    figures.plot_step_responses, figures.plot_loading_comparison, figures.plot_gain_comparison,
    figures.plot_cyclic_comparison, figures.plot_model_comparison,
])
def test_figure_is_a_png_of_the_expected_size(plot, runs, tmp_path):
    path = tmp_path / "nested" / f"{plot.__name__}.png"
    written = plot(runs, path)
    assert written == path and path.stat().st_size > 10_000
    assert png_size(path) == tuple(round(figures.DPI * side) for side in figures.FIGSIZE_IN)


def test_thinning_keeps_every_extreme():
    rng = np.random.default_rng(3)
    y = rng.standard_normal(SAMPLES)
    kept = figures._extreme_indices(y, max_points=500)
    assert len(kept) <= 502 and kept[0] == 0 and kept[-1] == SAMPLES - 1
    assert np.all(np.diff(kept) > 0)
    assert y[kept].max() == y.max() and y[kept].min() == y.min()
