"""Every sweep axis has a help line with its unit and a figure label that is valid math text."""

from matplotlib.mathtext import MathTextParser

from tuning.axis_labels import AXES_TABLE, axis_help, axis_label
from tuning.sweep import AXES


def test_every_axis_is_described_and_its_label_renders():
    assert set(AXES_TABLE) == set(AXES)
    parser = MathTextParser("agg")
    for name in AXES:
        assert axis_help(name)
        label = axis_label(name)
        math = label.split("$")[1]
        parser.parse(f"${math}$")  # raises on a malformed label
    assert axis_label("wc") == r"$\omega_c$ (rad/s)" and "(kg)" in axis_help("payload")
    assert axis_label("wo_wc") == r"$\omega_o/\omega_c$"  # a ratio has no unit
