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
    # probe of SNAP_REL: 29.95 is 0.07 % from 29.97003 (0.17 % from 30) and is taken as given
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


@pytest.mark.slow
def test_one_snapping_rule_for_given_and_inferred_rates():
    """parse_fps (a rate as given) and fps_from_rate (a rate inferred from time stamps) snap by
    the same rule: within SNAP_REL of a standard rate, else to the millisecond."""
    from liptorch.io.rates import SNAP_REL, STANDARD_FPS, snap_fps
    from liptorch.motion.sequences import fps_from_rate

    for x in np.arange(1.0, 130.0, 0.0007):
        assert fps_from_rate(float(x)) == parse_fps(float(x)), x
    for f in STANDARD_FPS:
        for sign in (-1, 1):
            inside, outside = float(f) * (1 + sign * 0.9 * SNAP_REL), float(f) * (1 + sign * 1.1 * SNAP_REL)
            assert snap_fps(inside) == f and parse_fps(inside) == f
            assert snap_fps(outside) != f and parse_fps(outside) != f  # (24 and 24000/1001 are 0.1 % apart)
