"""The training progress bar (rich): steps, steps/s, the ETA and the latest score."""

from __future__ import annotations


class TrainingProgress:
    """A rich progress bar with steps/s, the ETA and the latest score (silent when disabled)."""

    def __init__(self, enabled: bool, total: int, start: int, label: str):
        self.bar = None
        if enabled:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeRemainingColumn)

            self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[sps]} steps/s"), TimeRemainingColumn(),
                                TextColumn("score {task.fields[score]}"))
            self.bar.start()
            self.task = self.bar.add_task(label, total=total, completed=start, sps="-", score="-")

    def update(self, step: int, sps: float, score=None):
        if self.bar is not None:
            fields = {"sps": f"{sps:.0f}"}
            if score is not None:
                fields["score"] = f"{score:.1f}"
            self.bar.update(self.task, completed=step, **fields)

    def close(self):
        if self.bar is not None:
            self.bar.stop()
