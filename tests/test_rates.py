"""The one fps rule (liptorch.io.rates.parse_fps), used by inputs and media alike."""
from fractions import Fraction

import numpy as np
import pytest

from liptorch.errors import ConfigError, FrameInputError
from liptorch.io.rates import parse_fps


@pytest.mark.parametrize("value, want", [
    (25, Fraction(25)), (25.0, Fraction(25)), ("25", Fraction(25)), (np.int64(60), Fraction(60)),
    (Fraction(30000, 1001), Fraction(30000, 1001)), ("30000/1001", Fraction(30000, 1001)),
    ("29.97", Fraction(30000, 1001)), (29.97, Fraction(30000, 1001)),
    (23.976, Fraction(24000, 1001)), (59.94, Fraction(60000, 1001)),
    (119.88, Fraction(120000, 1001)), (29.979, Fraction(30000, 1001)),  # within 0.01 fps
    (12.5, Fraction(25, 2)), ("47.123", Fraction(47123, 1000)), (np.array([60000, 1001]),
                                                                  Fraction(60000, 1001)),
    (1, Fraction(1)), (1000, Fraction(1000)), ("1000/1", Fraction(1000)), (np.array(24.0), 24),
])
def test_accepted(value, want):
    assert parse_fps(value) == want


def test_just_outside_the_ntsc_snap_is_kept():
    # probe of NTSC_SNAP: 29.95 is 0.02 from 29.97003 and is taken as given
    assert parse_fps(29.95) == Fraction(2995, 100)


@pytest.mark.parametrize("value, shown", [
    (1e-9, "1e-09"), (0, "got 0"), (-25, "-25"), (float("nan"), "nan"), (float("inf"), "inf"),
    ("abc", "'abc'"), ("30/0", "zero denominator"), (1000.5, "1000.5"), (0.999, "0.999"),
    ("1e-9", "'1e-9'"), (True, "True"), (None, "None"), (np.array([1, 2, 3]), "shape (3,)"),
    ("-30000/1001", "-30000/1001"), (np.array([30, 0]), "zero denominator"),
])
def test_refused_showing_the_actual_value(value, shown):
    with pytest.raises(ConfigError) as exc:
        parse_fps(value)
    msg = str(exc.value)
    assert msg.startswith("fps: expected a frame rate of 1 to 1000 frames/s") and shown in msg, msg
    assert "\n" not in msg


def test_name_and_error_class():
    with pytest.raises(FrameInputError, match=r"^frames file x: fps: .*got 0\.001"):
        parse_fps(0.001, "frames file x: fps", FrameInputError)
