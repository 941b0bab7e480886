"""What a stimulus-set run reads and animates once: :class:`RowCache` (speakers, motion
models, animators, transcripts, and the animations that several rows show)."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..speaking.framesfile import FramesFile, build_frames, load_frames
from .plan import RowPlan

log = logging.getLogger(__name__)

__all__ = ["RowCache"]


class RowCache:
    """What a run reads and animates once: speakers, motion models and their animators, the
    transcripts, and each transcript row's frames, kept while later rows still need them
    (``uses``: how many rows of the run have each :attr:`~liptorch.stimuli.plan.RowPlan.key`)."""

    def __init__(self, speak, uses: dict):
        self.speak = speak
        self.uses = dict(uses)
        self._speakers: dict[str, Any] = {}
        self._motions: dict[str, Any] = {}
        self._animators: dict[tuple, Any] = {}
        self._transcripts: dict[tuple, Any] = {}
        self._frames: dict[tuple, FramesFile] = {}

    def speaker(self, p: Path):
        """The speaker file at ``p`` (read once per run)."""
        from ..fitting.speaker import load_speaker

        if str(p) not in self._speakers:
            self._speakers[str(p)] = load_speaker(p)
        return self._speakers[str(p)]

    def motion(self, p: Path):
        """The motion model at ``p`` (read once per run)."""
        from ..motion.pca import load_motion

        if str(p) not in self._motions:
            self._motions[str(p)] = load_motion(p)
        return self._motions[str(p)]

    def transcript(self, col: str, p: Path, tier: str | None):
        """The transcript of column ``col``, read and its phones checked once (ConfigError
        naming the column)."""
        from ..speech.errors import TranscriptError
        from ..speech.phonesets import detect_phoneset, visemes
        from ..speech.transcripts import read_transcript
        from ..speech.visemes import as_table

        key = (str(p), tier)
        if key not in self._transcripts:
            try:
                t = read_transcript(p, tier)
                visemes(t, self.speak.phoneset or detect_phoneset(t),
                        as_table(self.speak.visemes).mapping())
            except TranscriptError as exc:
                raise ConfigError(f"{col}: {exc}") from None
            self._transcripts[key] = t
        return self._transcripts[key]

    def animator(self, plan: RowPlan, speaker, motion):
        """The :class:`~liptorch.animation.animator.LipAnimator` of the row's speaker and motion
        model (made once per pair)."""
        from ..animation.animator import LipAnimator

        key = (str(plan.speaker), str(plan.motion))
        if key not in self._animators:
            self._animators[key] = LipAnimator.from_speaker(speaker, motion)
        return self._animators[key]

    def frames(self, plan: RowPlan) -> FramesFile:
        """The row's frames file: loaded, animated from its coeffs, or spoken from its
        transcript (kept for the later rows of the same animation)."""
        if plan.frames_path is not None:
            return load_frames(plan.frames_path)
        speaker, motion = self.speaker(plan.speaker), self.motion(plan.motion)
        if plan.transcript is None:
            from ..motion.sequences import load_coeffs

            seq = load_coeffs(plan.coeffs, motion.n_components)
            return build_frames(speaker, motion, seq.coeffs, seq.fps, seq.time)
        key = plan.key
        if key in self._frames:
            log.info("%s: the animation made for an earlier row", plan.transcript)
            return self._frames[key]
        from ..speaking import utterance

        a = self.transcript("transcript", plan.transcript, plan.tier)
        animator = self.animator(plan, speaker, motion)
        if plan.blend is None:
            (utt,) = utterance.speak(speaker, motion, [a], self.speak, animator=animator)
        else:
            b = self.transcript("blend", plan.blend, plan.tier)
            (utt,) = utterance.speak_continuum(speaker, motion, [(a, b, plan.weight)],
                                               self.speak, animator=animator)
        if self.uses.get(key, 0) > 1:
            self._frames[key] = utt.frames
        return utt.frames

    def done(self, key: tuple | None) -> None:
        """A row of ``key`` is finished: forget its frames once no later row needs them."""
        if key is None or key not in self.uses:
            return
        self.uses[key] -= 1
        if self.uses[key] <= 0:
            self._frames.pop(key, None)
