"""The speaking stage: speech + animation -> a frames file (above animation and speech, below render).

Modules: :mod:`.utterance` (:func:`speak`, :func:`speak_continuum`: transcript -> per-frame lips),
:mod:`.framesfile` (the ``liptorch-frames/1`` file: build, validate, save, load).
"""
