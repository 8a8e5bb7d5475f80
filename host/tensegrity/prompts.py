"""The operator at the console, as in the authors' and the lab's code: reset the robot before a
trial, then keep, retry or zero it."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .trial import TrialResult

CHOICES = {
    "k": "kept",
    "": "kept",
    "keep": "kept",
    "r": "retried",
    "retry": "retried",
    "z": "zeroed",
    "zero": "zeroed",
}


class ConsoleOperator:
    def __init__(
        self, ask: Callable[[str], str] = input, say: Callable[[str], None] = print
    ) -> None:
        self.ask = ask
        self.say = say

    def before_trial(self, trial: int, x: np.ndarray) -> None:
        gait = " ".join(f"{v:.3f}" for v in x)
        self.ask(f"trial {trial + 1}: gait {gait}. Reset the robot, then press Enter ")

    def after_trial(self, trial: int, x: np.ndarray, result: TrialResult) -> str:
        turned = " (stopped: yaw over the limit)" if result.stopped_on_yaw else ""
        self.say(
            f"  {result.distance_cm:.1f} cm in {result.duration_s:.1f} s: "
            f"{result.speed_cm_s:.2f} cm/s{turned}"
        )
        while True:
            answer = self.ask("  [k]eep, [r]etry or [z]ero? ").strip().lower()
            if answer in CHOICES:
                return CHOICES[answer]
            self.say("  answer k, r or z")
