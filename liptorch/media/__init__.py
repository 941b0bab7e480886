"""Stimulus sets (being moved to ``liptorch.stimuli``): the manifest, the serial and Ray engines
and :func:`~liptorch.media.stimulus.render_video` (frames file -> video)."""
