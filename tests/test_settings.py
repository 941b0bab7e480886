"""Every field of every settings dataclass is validated in ``__post_init__``: a bad value is a
one-line ConfigError naming the field, what was expected and the value given."""
from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest

from liptorch.render.compose import Colors
from liptorch.demo import DemoSettings
from liptorch.errors import ConfigError
from liptorch.fitting.fit import FitSettings
from liptorch.geometry.model import LipConfig
from liptorch.render.renderer import RenderSettings
from liptorch.sources.scanner import ScanSettings
from liptorch.stimuli.one_video import VideoSettings
from liptorch.stimuli.run import StimuliSettings
from liptorch.speech.voice import VoiceSettings
from liptorch.sources.synth import Articulation, SpeakerParams
from liptorch.fitting.targets import TargetSettings

NAN, INF = float("nan"), float("inf")

# (class, field, bad value, what the message must say after "field: ")
BAD = [
    # LipConfig
    (LipConfig, "depth_mm", NAN, "expected a finite number of mm in (5, 60]"),
    (LipConfig, "depth_mm", 25.0, "expected 8 < d_c < 20 mm"),
    (LipConfig, "depth_mm", True, "expected a finite number"),
    (LipConfig, "allow_any_depth", 1, "expected True or False, got 1"),
    (LipConfig, "n_upper", 1, "expected an integer in [2, 200], got 1"),
    (LipConfig, "n_upper", 40.0, "expected an integer in [2, 200], got 40.0"),
    (LipConfig, "n_upper", 10**6, "expected an integer in [2, 200]"),  # 10⁶ sections: gigabytes per batch
    (LipConfig, "n_lower", True, "expected an integer in [2, 200], got True"),
    (LipConfig, "upper_density", 5.0, "expected a finite number in (-1, 1), got 5.0"),
    (LipConfig, "upper_density", 1.0, "expected a finite number in (-1, 1), got 1.0"),  # sections meet
    (LipConfig, "lower_density", -1.0, "expected a finite number in (-1, 1)"),
    (LipConfig, "lower_density", NAN, "expected a finite number in (-1, 1)"),
    (LipConfig, "samples", 2, "expected an integer in [3, 128], got 2"),
    (LipConfig, "samples", 100000, "expected an integer in [3, 128]"),
    (LipConfig, "visible_samples", 16, "expected an integer in [2, 15], got 16"),
    (LipConfig, "visible_samples", 7.5, "expected an integer in [2, 15]"),
    (LipConfig, "resample", 4, "expected an integer in [8, 4096], got 4"),
    (LipConfig, "resample", 10**9, "expected an integer in [8, 4096]"),
    (LipConfig, "blend_x", 0.0, "expected a finite number in (0, 0.5], got 0.0"),
    (LipConfig, "blend_x", 0.6, "expected a finite number in (0, 0.5]"),
    (LipConfig, "lip_height_upper", (0.7,), "expected 2 numbers, got (0.7,)"),
    (LipConfig, "lip_height_upper", (0.7, 2.0), "expected (κ, φ) with 0 < κ ≤ 3 and 0 < φ ≤ 1"),
    (LipConfig, "lip_height_lower", (NAN, 0.5), "expected 2 finite numbers, each > 0"),
    (LipConfig, "lip_height_lower", "0.8 0.5", "expected 2 numbers"),
    (LipConfig, "min_height_mm", 0.0, "expected a finite number of mm in (0, 20], got 0.0"),
    (LipConfig, "smooth_passes", -1, "expected an integer in [0, 100], got -1"),
    (LipConfig, "smooth_passes", 1.5, "expected an integer in [0, 100]"),
    (LipConfig, "smooth_max_shift_mm", -0.1, "expected a finite number of mm in [0, 10]"),
    (LipConfig, "smooth_max_shift_mm", INF, "expected a finite number of mm in [0, 10]"),
    (LipConfig, "turn_iters", 0, "expected an integer in [1, 100], got 0"),
    (LipConfig, "texture_fold", 1.5, "expected a finite number in [0, 1], got 1.5"),
    (LipConfig, "upper_params", (0.0,) * 5, "expected 6 numbers"),
    (LipConfig, "upper_params", (0, 0, 0, 0, 0, NAN), "expected 6 finite numbers, each in [-5, 5]"),
    (LipConfig, "lower_params", (0, 0, 0, 99, 0, 0), "expected 6 finite numbers, each in [-5, 5]"),
    (LipConfig, "control_prior", "mri", "expected one of seed, learned, got 'mri'"),
    # FitSettings, TargetSettings
    (FitSettings, "optimizer", "adam", "expected one of autograd, nelder-mead, got 'adam'"),
    (FitSettings, "w_curve", -1.0, "expected a finite number in [0, 1000], got -1.0"),
    (FitSettings, "w_smooth", NAN, "expected a finite number in [0, 1000]"),
    (FitSettings, "w_prior", "0.1", "expected a finite number in [0, 1000], got '0.1'"),
    (FitSettings, "prior", "gaussian", "expected one of fixed, learned, got 'gaussian'"),
    (FitSettings, "w_learned", -1.0, "expected a finite number in [0, 1000], got -1.0"),
    (FitSettings, "w_conditional", 2000.0, "expected a finite number in [0, 1000], got 2000.0"),
    (FitSettings, "w_hidden", NAN, "expected a finite number in [0, 1000]"),
    (FitSettings, "w_smooth_hidden", -0.1, "expected a finite number in [0, 1000], got -0.1"),
    (FitSettings, "hidden_anchor", "prior", "expected one of mean, start, got 'prior'"),
    (FitSettings, "hidden_shift", "move", "expected one of hold, shrunk, got 'move'"),
    (FitSettings, "shift_threshold", NAN, "expected a finite number in [0, 1000]"),
    (FitSettings, "lm_iters", -1, "expected an integer in [0, 10000], got -1"),
    (FitSettings, "lm_iters", 20.0, "expected an integer in [0, 10000]"),
    (FitSettings, "lbfgs_iters", True, "expected an integer in [0, 10000], got True"),
    (FitSettings, "targets", {}, "expected a TargetSettings, got dict"),
    (FitSettings, "jacobian", "numeric", "expected one of analytic, autograd, got 'numeric'"),
    (TargetSettings, "crop_margin_mm", -1.0, "expected a finite number of mm in [0, 200]"),
    (TargetSettings, "start_tol_mm", 0.0, "expected a finite number of mm in (0, 50], got 0.0"),
    (TargetSettings, "end_tol_mm", INF, "expected a finite number of mm in (0, 50]"),
    (TargetSettings, "box_margin_mm", -1.0, "expected a finite number of mm in [0, 200], got -1.0"),
    (TargetSettings, "method", "fast", "expected one of batched, per-section, got 'fast'"),
    # ScanSettings
    (ScanSettings, "axis_origin", (0, 0), "expected 3 finite numbers"),
    (ScanSettings, "axis_direction", (0, 0, 0), "expected a non-zero vector"),
    (ScanSettings, "front", (0, 1, 0), "expected a direction not parallel to the axis"),
    (ScanSettings, "dtheta_deg", 0.0, "expected a finite number in [0.01, 90], got 0.0"),
    (ScanSettings, "dtheta_deg", 1e-6, "expected a finite number in [0.01, 90]"),
    (ScanSettings, "dtheta_deg", True, "expected a finite number in [0.01, 90], got True"),
    (ScanSettings, "dz_mm", -1.0, "expected a finite number of mm in [0.01, 100]"),
    (ScanSettings, "noise_mm", NAN, "expected a finite number of mm in [0, 50]"),
    (ScanSettings, "seed", -1, "expected an integer in [0, 9223372036854775807], got -1"),
    (ScanSettings, "seed", 1.0, "expected an integer in [0, "),
    (ScanSettings, "theta_range_deg", (10, -10), "expected finite lo < hi"),
    (ScanSettings, "theta_range_deg", (-200, 10), "expected a range within [-180, 180]"),
    (ScanSettings, "z_range_mm", (5, 5), "expected finite lo < hi"),
    (ScanSettings, "z_range_mm", (0, 1e6), "expected a range of at most 10 m"),
    (ScanSettings, "max_range_mm", 0.0, "expected a finite number of mm in (0, 10000], got 0.0"),
    (ScanSettings, "max_jump_mm", NAN, "expected a finite number of mm in (0, 10000]"),
    # RenderSettings
    (RenderSettings, "width", 0, "expected an integer in 1..8192, got 0"),
    (RenderSettings, "width", 64.0, "expected an integer in 1..8192"),
    (RenderSettings, "height", True, "expected an integer in 1..8192, got True"),
    (RenderSettings, "camera", "top", "expected one of ('front', 'three-quarter', 'profile')"),
    (RenderSettings, "camera", NAN, "expected a finite azimuth"),
    (RenderSettings, "elevation_deg", 90.0, "expected a finite number in [-89, 89], got 90.0"),
    (RenderSettings, "elevation_deg", True, "expected a finite number in [-89, 89], got True"),
    (RenderSettings, "yfov_deg", NAN, "expected a finite number in [1, 150]"),
    (RenderSettings, "background", (0.1, 0.2, 2.0), "expected 3 numbers in [0, 1]"),
    (RenderSettings, "background", (True, False, True), "expected 3 numbers in [0, 1]"),
    (RenderSettings, "target_center", (0, NAN, 0), "expected 3 finite numbers"),
    (RenderSettings, "target_radius", -1.0, "expected a positive number of mm or None"),
    (RenderSettings, "target_radius", True, "expected a positive number of mm or None, got True"),
    (RenderSettings, "distance_mm", INF, "expected a positive number of mm or None"),
    (RenderSettings, "margin", 0.1, "expected a finite number in [0.2, 10], got 0.1"),
    (RenderSettings, "key_light", (0, 0, 0), "expected a non-zero direction"),
    (RenderSettings, "light_space", "model", "expected 'camera' or 'world'"),
    (RenderSettings, "key_intensity", -0.5, "expected a finite number in [0, 4]"),
    (RenderSettings, "ambient", NAN, "expected a finite number in [0, 4]"),
    (RenderSettings, "specular", 5.0, "expected a finite number in [0, 4]"),
    (RenderSettings, "shininess", 0.5, "expected a finite number in [1, 512]"),
    (RenderSettings, "rim", True, "expected a finite number in [0, 4], got True"),
    (RenderSettings, "shading", "flat", "expected one of ('smooth', 'unlit')"),
    (RenderSettings, "antialias", 1, "expected True or False, got 1"),
    # VideoSettings (fps: parsed by liptorch.io.rates.parse_fps, tested with it), StimuliSettings
    (VideoSettings, "width", 1, "expected an integer in 2..8192, got 1"),
    (VideoSettings, "height", 480.0, "expected an integer in 2..8192"),
    (VideoSettings, "camera", "top", "expected one of ('front', 'three-quarter', 'profile')"),
    (VideoSettings, "framing", "lips", "expected 'face' or 'mouth', got 'lips'"),
    (VideoSettings, "audio", 44100, "expected None, a WAV path or a (samples, rate) tuple, got int"),
    (VideoSettings, "audio_offset_ms", NAN, "expected a finite number in [-60000, 60000]"),
    (VideoSettings, "audio_offset_ms", 1e9, "expected a finite number in [-60000, 60000]"),
    (VideoSettings, "png_dir", 3, "expected None or a directory path, got int"),
    (VideoSettings, "static_frame", -1, "expected None or a frame index >= 0, got -1"),
    (VideoSettings, "static_frame", True, "expected None or a frame index >= 0, got True"),
    (VideoSettings, "antialias", "yes", "expected True or False, got 'yes'"),
    (VideoSettings, "crf", 52, "expected an integer in [0, 51], got 52"),
    (VideoSettings, "crf", 18.0, "expected an integer in [0, 51]"),
    (VideoSettings, "preset", "turbo", "expected one of ultrafast, superfast"),
    (VideoSettings, "elevation_deg", -90.0, "expected a finite number in [-89, 89]"),
    (StimuliSettings, "video", {"width": 64}, "expected a VideoSettings, got dict"),
    (StimuliSettings, "speak", {"fps": 60}, "expected a SpeakSettings, got dict"),
    (StimuliSettings, "dictionary", 5, "expected a CMUdict file path or None, got int"),
    # DemoSettings
    (DemoSettings, "output", 5, "expected a video path, got int"),
    (DemoSettings, "output", "demo.avi", "expected a .mp4 or .mov path, got 'demo.avi'"),
    (DemoSettings, "seed", -1, "expected an integer in [0, "),
    (DemoSettings, "synthetic", "yes", "expected True or False, got 'yes'"),
    (DemoSettings, "textgrid", "no/such.TextGrid", "expected an existing TextGrid or .pho file, got"),
    (DemoSettings, "textgrid", 3, "expected None or a path to TextGrid or .pho file, got int"),
    (DemoSettings, "tier", "", "expected None or a tier name, got ''"),
    (DemoSettings, "audio", "no/such.wav", "expected an existing sound file, got 'no/such.wav'"),
    (DemoSettings, "audio", __file__, "expected a readable sound file, got"),  # a file, but not a sound file
    (DemoSettings, "fps", 0, "expected"),  # the message is liptorch.io.rates.parse_fps's
    (DemoSettings, "fps", "fast", "expected"),
    (DemoSettings, "postures", 2, "expected an integer in [3, 5000], got 2"),
    (DemoSettings, "postures", 10**7, "expected an integer in [3, 5000]"),
    (DemoSettings, "components", 60, "expected an integer in [1, 59], got 60"),
    (DemoSettings, "size", (641, 480), "expected an even width and height, got 641 × 480"),
    (DemoSettings, "size", (640,), "expected (width, height)"),
    (DemoSettings, "size", (8, 8), "expected an integer in [16, 4096], got 8"),
    (DemoSettings, "sheet_tile", (320.0, 240), "expected an integer in [16, 4096], got 320.0"),
    (DemoSettings, "render", 1, "expected True or False, got 1"),
    # VoiceSettings
    (VoiceSettings, "rate", 8000, "expected an integer in [16000, 96000], got 8000"),
    (VoiceSettings, "rate", 16000.0, "expected an integer in [16000, 96000]"),
    (VoiceSettings, "f0_start_hz", 20.0, "expected a finite number in [50, 400], got 20.0"),
    (VoiceSettings, "f0_end_hz", NAN, "expected a finite number in [50, 400]"),
    (VoiceSettings, "accent_hz", -1.0, "expected a finite number in [0, 100]"),
    (VoiceSettings, "peak", 0.0, "expected a finite number in (0, 1]"),
    (VoiceSettings, "peak", 1.5, "expected a finite number in (0, 1]"),
    (VoiceSettings, "seed", -1, "expected an integer in [0, "),
    # SpeakerParams (ranges in liptorch.sources.synth.params.PARAM_RANGES), Articulation
    (SpeakerParams, "seed", -1, "expected an integer >= 0, got -1"),
    (SpeakerParams, "seed", True, "expected an integer >= 0, got True"),
    (SpeakerParams, "mouth_width_mm", 5.0, "expected a number in [20, 90], got 5.0"),
    (SpeakerParams, "mouth_width_mm", "51", "expected a number in [20, 90], got '51'"),
    (SpeakerParams, "upper_lip_height_mm", NAN, "expected a number in [2, 20]"),
    (SpeakerParams, "lower_lip_height_mm", 30.0, "expected a number in [2, 20]"),
    (SpeakerParams, "upper_lip_protrusion_mm", 0.0, "expected a number in [0.5, 10]"),
    (SpeakerParams, "lower_lip_protrusion_mm", INF, "expected a number in [0.5, 10]"),
    (SpeakerParams, "bow_depth_mm", -1.0, "expected a number in [0, 5]"),
    (SpeakerParams, "opening_mm", True, "expected a number in [0, 25], got True"),
    (SpeakerParams, "head_radius_mm", 10.0, "expected a number in [50, 150]"),
    (SpeakerParams, "inner_depth_mm", 40.0, "expected a number in [6, 30]"),
    (SpeakerParams, "corner_lift_mm", 9.0, "expected a number in [-5, 5]"),
    (SpeakerParams, "upper_exponent", 1.0, "expected a number in [2, 5]"),
    (SpeakerParams, "lower_exponent", None, "expected a number in [2, 5], got None"),
    (SpeakerParams, "inner_corner_inset", 0.5, "expected a number in ["),
    (SpeakerParams, "contour_noise_r_mm", -0.1, "expected a number in [0, 5]"),
    (SpeakerParams, "contour_noise_tz_mm", 3.0, "expected a number in [0, 2]"),
    (Articulation, "opening_mm", 30.0, "expected a number in [-5, 25]"),
    (Articulation, "spread", NAN, "expected a number in [-0.3, 0.3]"),
    (Articulation, "protrusion_mm", True, "expected a number in [0, 6], got True"),
    (Articulation, "jaw_mm", -1.0, "expected a number in [0, 25]"),
    # Colors
    *[(Colors, f.name, v, "expected 3 ") for f in dataclasses.fields(Colors)
      for v in ((0.5, 0.5), (0.5, 0.5, 1.5), (0.5, NAN, 0.5))],
]

CLASSES = (LipConfig, FitSettings, TargetSettings, ScanSettings, RenderSettings, VideoSettings, StimuliSettings,
           DemoSettings, VoiceSettings, SpeakerParams, Articulation, Colors)
NOT_HERE = {(VideoSettings, "fps")}  # parsed by liptorch.io.rates.parse_fps (tests/test_video.py)


@pytest.mark.parametrize("cls, name, value, expect", BAD,
                         ids=[f"{c.__name__}.{n}={v!r}" for c, n, v, _ in BAD])
def test_bad_field_refused(cls, name, value, expect):
    with pytest.raises(ConfigError) as info:
        cls(**{name: value})
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{name}: expected") and expect in msg, msg


def test_every_field_has_a_bad_value():
    """The table covers every field of every settings dataclass (a new field needs its row)."""
    covered = {(c, n) for c, n, _, _ in BAD}
    for cls in CLASSES:
        for f in dataclasses.fields(cls):
            if (cls, f.name) not in NOT_HERE:
                assert (cls, f.name) in covered, f"{cls.__name__}.{f.name} has no bad value in the table"


@pytest.mark.parametrize("cls", CLASSES, ids=[c.__name__ for c in CLASSES])
def test_defaults_valid_and_stable(cls):
    """The defaults pass, and re-validating a validated instance changes nothing."""
    a = cls()
    b = cls(**{f.name: getattr(a, f.name) for f in dataclasses.fields(cls)})
    assert a == b


def test_own_control_points_need_the_seed_prior():
    """Own upper/lower params are refused with the learned prior (it would ignore them without a
    word), taken with control_prior='seed'."""
    own = (-0.2, 0.4, 0.1, 1.3, 0.8, 0.8)
    with pytest.raises(ConfigError, match=r"^upper_params: expected the ATR method's values with control_prior='learned'"):
        LipConfig(upper_params=own)
    c = LipConfig(upper_params=own, control_prior="seed")
    assert c.upper_params == own
    c.lower_params = own  # a seed-prior config takes them after construction too
    assert c.lower_params == own
    with pytest.raises(ConfigError, match=r"^lower_params: expected the ATR method's values"):
        LipConfig(lower_params=own)
    with pytest.raises(ConfigError, match="upper_params"):
        c.control_prior = "learned"  # checked on a copy: c keeps "seed"
    assert c.control_prior == "seed"


def test_values_normalised():
    """numpy scalars and lists (as read back from files) become Python numbers and tuples, so a
    settings object read from a file compares and hashes like one built in code."""
    c = LipConfig(n_upper=np.int64(40), depth_mm=np.float32(12.0), lip_height_upper=[0.7, 0.45],
                  upper_params=list(LipConfig().upper_params))
    assert c == LipConfig()
    assert type(c.n_upper) is int and type(c.depth_mm) is float and isinstance(c.lip_height_upper, tuple)
    assert DemoSettings(fps="30", size=[320, 240]).size == (320, 240)
    assert DemoSettings(fps="30").fps == Fraction(30)


def test_density_limit_is_where_sections_fold():
    """|a| < 1 is exactly where x = u + a·sin(2πu)/(2π) stays increasing: just inside, the
    sections are in order; at a > 1 (allowed before) they fold back."""
    from liptorch.geometry.sections import SectionLayout

    inside = LipConfig(upper_density=0.999, lower_density=-0.999).layout
    for lay in (inside,):
        x = lay.x().numpy()
        up, lo = lay.strips()
        assert np.all(np.diff(x[up]) > 0) and np.all(np.diff(x[lo]) > 0)
    folded = SectionLayout(40, 20, 5.0, 0.0).x().numpy()  # what upper_density=5 used to build
    assert not np.all(np.diff(folded[SectionLayout(40, 20, 5.0, 0.0).strips()[0]]) > 0)


def test_turn_iters_zero_is_a_config_error_everywhere():
    """turn_iters = 0 used to raise UnboundLocalError in thickness.turn_toward; a config changed
    after it was checked is caught there too."""
    from liptorch.geometry.contours import contours_from_dict
    from liptorch.geometry.model import LipModel

    from conftest import analytic_contours_doc

    with pytest.raises(ConfigError, match=r"^turn_iters: expected an integer in \[1, 100\], got 0$"):
        LipConfig(turn_iters=0)
    model = LipModel(LipConfig())
    with pytest.raises(ConfigError, match=r"^turn_iters: expected an integer in \[1, 100\], got 0$"):
        model.config.turn_iters = 0  # a field set later is checked too
    assert model.config.turn_iters == 2  # and the refused value was not kept
    object.__setattr__(model.config, "turn_iters", 0)  # past every check: thickness still refuses it
    with pytest.raises(ConfigError, match=r"^turn_iters: expected an integer (≥ 1|in \[1, 100\]), got 0$"):
        model(contours_from_dict(analytic_contours_doc()), "thickness")


def test_lipconfig_fields_set_later_are_checked():
    c = LipConfig()
    c.smooth_passes = np.int64(3)  # accepted, normalised
    assert c == LipConfig(smooth_passes=3) and type(c.smooth_passes) is int
    for name, bad in (("upper_density", 5.0), ("n_upper", True), ("depth_mm", float("nan")), ("samples", 5)):
        before = getattr(c, name)
        with pytest.raises(ConfigError):
            setattr(c, name, bad)
        assert getattr(c, name) == before


def test_scan_grid_that_would_allocate_gigabytes_is_refused():
    """A fine grid over a known z range is refused when the settings are made (with the mesh's
    own z range, virtual_scan checks it before casting)."""
    from liptorch.sources.scanner import MAX_RAYS

    with pytest.raises(ConfigError, match=r"^dtheta_deg, dz_mm: expected a range image of at most 4000000 rays, "
                                          r"got 20001 θ steps × 20001 z steps"):
        ScanSettings(dtheta_deg=0.01, dz_mm=0.01, theta_range_deg=(-100, 100), z_range_mm=(-100, 100))
    ScanSettings(dtheta_deg=0.01, dz_mm=0.01, theta_range_deg=(-1, 1), z_range_mm=(-1, 1))  # small: fine
    assert MAX_RAYS * 100 < 1e9  # about 100 bytes a ray on the way: well under a GB


def test_render_pixel_limit():
    with pytest.raises(ConfigError, match=r"^width × height: expected at most 33177600 pixels"):
        RenderSettings(width=8192, height=8192)
    with pytest.raises(ConfigError, match=r"^width × height: expected at most 33177600 pixels"):
        VideoSettings(width=8192, height=8192)


@pytest.mark.parametrize("kw, expect", [
    ({"chunk": 0}, r"^chunk: expected an integer in \[1, 1048576\], got 0$"),
    ({"chunk": 2.0}, r"^chunk: expected an integer"),
    ({"contact": 1}, r"^contact: expected True or False, got 1$"),
    ({"contact_passes": 0}, r"^contact_passes: expected an integer in \[1, 100\], got 0$"),
    ({"contact_tol_mm": 0.0}, r"^contact_tol_mm: expected a finite number in \(0, 5\], got 0.0$"),
    ({"contact_tol_mm": NAN}, r"^contact_tol_mm: expected a finite number"),
])
def test_animator_settings(kw, expect):
    """LipAnimator's own settings (the native rig copies them into its C struct)."""
    from liptorch.animation.animator import LipAnimator
    from liptorch.geometry.model import default_params

    cfg = LipConfig()
    with pytest.raises(ConfigError, match=expect):
        LipAnimator(default_params(cfg), cfg, None, None, **kw)
