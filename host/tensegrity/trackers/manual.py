"""Manual entry: the operator measures the distance and says whether the robot turned too much."""

from __future__ import annotations

from collections.abc import Callable

from . import Pose, TrackingLost


class ManualTracker:
    live = False

    def __init__(self, ask: Callable[[str], str] = input) -> None:
        self.ask = ask

    def final(self) -> tuple[float, bool]:
        """Distance in cm and whether the yaw exceeded the limit, from the operator."""
        while True:
            text = self.ask("distance covered (cm, or 'lost' if not measured): ").strip()
            if text.lower() == "lost":
                raise TrackingLost("the operator could not measure the distance")
            try:
                distance = float(text)
            except ValueError:
                continue
            if distance >= 0 and distance == distance:
                break
        turned = self.ask("did it turn more than 1 rad (57 deg)? [y/N]: ").strip().lower()
        return distance, turned in ("y", "yes")

    def pose(self) -> Pose:
        raise TrackingLost("manual tracking gives no live pose")

    def close(self) -> None:
        pass
