"""Fig. 14 draws a processed frame and reports the measured error."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from castopt.errors import ParameterError  # noqa: E402
from castopt.figures import fig14  # noqa: E402


def test_fig14_tracks_the_target_it_draws() -> None:
    fig = fig14.make({"target_x": "0.25", "target_y": "1.9", "k1": "0"})
    facts = fig.castopt_facts
    assert facts["status"] == "ok" and facts["n_markers"] == 8
    assert facts["error_mm"] < 1.0
    assert facts["tracked_position_m"][0] == pytest.approx(0.25, abs=1e-3)
    labels = [ax.get_xlabel() for ax in fig.axes]
    assert "u [px]" in labels and any(label.startswith("x [m]") for label in labels)
    plt.close(fig)


def test_fig14_rejects_bad_overrides() -> None:
    with pytest.raises(ParameterError, match="scene.target_x"):
        fig14.make({"target_x": "9"})
    with pytest.raises(ParameterError, match="unknown parameter"):
        fig14.make({"colour": "green"})
