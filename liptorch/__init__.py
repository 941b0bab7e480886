"""liptorch: speaker-specific 3D lip models from laser range scans (the ATR method: Kuratate, Hsu
and Riley, "Creating speaker specific 3D lip models using 3D range data"), regenerated for every
frame of a talking-head animation and rendered as audio-visual stimuli.

The names a Python user needs, loaded lazily (``import liptorch`` imports neither torch nor the
renderer; each name imports its module the first time it is used):

==================  =========================================  ========================================
name                what                                       defined in
==================  =========================================  ========================================
``LipConfig``       the lip model's settings                   :mod:`liptorch.geometry.model`
``LipModel``        the lip model (a torch module)             :mod:`liptorch.geometry.model`
``load_contours``   a contour file (scanner axis, lip paths)   :mod:`liptorch.geometry.contours`
``load_scan``       a range scan mesh                          :mod:`liptorch.fitting.scanio`
``fit_speaker``     fit the lip model to a scan                :mod:`liptorch.fitting.fit`
``Speaker``         a fitted speaker                           :mod:`liptorch.fitting.speaker`
``save_speaker``    write a speaker file                       :mod:`liptorch.fitting.speaker`
``load_speaker``    read a speaker file                        :mod:`liptorch.fitting.speaker`
``MotionModel``     the PCA motion model                       :mod:`liptorch.motion.pca`
``load_motion``     read a motion model file                   :mod:`liptorch.motion.pca`
``LipAnimator``     per-frame lips from motion coefficients    :mod:`liptorch.animation.animator`
``speak``           transcripts -> per-frame lips              :mod:`liptorch.speaking.utterance`
``render_video``    a frames file -> a stimulus video          :mod:`liptorch.stimuli.one_video`
``make_stimuli``    a manifest -> a stimulus set               :mod:`liptorch.stimuli.make`
``LiptorchError``   the base of every error liptorch raises    :mod:`liptorch.errors`
==================  =========================================  ========================================
"""
from .exports import lazy_exports

__version__ = "0.1.0"

# public name -> the module that defines it: the one table to update when a module moves
_API = {
    "LipConfig": "liptorch.geometry.model",
    "LipModel": "liptorch.geometry.model",
    "load_contours": "liptorch.geometry.contours",
    "load_scan": "liptorch.fitting.scanio",
    "fit_speaker": "liptorch.fitting.fit",
    "Speaker": "liptorch.fitting.speaker",
    "save_speaker": "liptorch.fitting.speaker",
    "load_speaker": "liptorch.fitting.speaker",
    "MotionModel": "liptorch.motion.pca",
    "load_motion": "liptorch.motion.pca",
    "LipAnimator": "liptorch.animation.animator",
    "speak": "liptorch.speaking.utterance",
    "render_video": "liptorch.stimuli.one_video",
    "make_stimuli": "liptorch.stimuli.make",
    "LiptorchError": "liptorch.errors",
}

__all__ = ["__version__", *_API]

__getattr__, __dir__ = lazy_exports(__name__, _API)
