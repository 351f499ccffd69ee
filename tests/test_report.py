"""throwopt.experiment.report: every figure is written, is a real image, and report.md links it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from plan_double import DoubleExperiment

from throwopt.experiment.report import FIGURES, write_report

pytestmark = [pytest.mark.timeout(120), pytest.mark.slow]


def test_report_has_every_figure_and_the_tables(
    tmp_path, double_experiment: DoubleExperiment
) -> None:
    import matplotlib.image as mpimg

    experiment = dataclasses.replace(
        double_experiment.experiment, skipped=("no real recordings: (test) skipped",)
    )
    report = write_report(experiment, tmp_path)
    text = report.read_text()
    assert len(FIGURES) >= 4
    for name in FIGURES:
        path = tmp_path / name
        assert path.is_file(), name
        image = mpimg.imread(path)
        assert image.shape[0] > 200 and image.shape[1] > 300, (name, image.shape)
        assert float(np.std(image[..., :3])) > 0.01, f"{name} is blank"
        assert f"]({name})" in text
    for heading in ("## Summary", "## Checks", "## Trials", "syn-00", "syn-01"):
        assert heading in text
    assert "no real recordings" in text
