"""Run core generators from Blender: blocking in background mode, as a modal timer in the UI.

A core job is a generator yielding :class:`core.progress.Progress` and returning a result.
:class:`JobRunner` advances it in time slices and cancels it by closing the generator (the
job's ``finally`` blocks undo partial work). :class:`ModalJobOperator` is the operator base:
subclasses implement ``make_job(context)`` and ``finish(context, result)``, and nothing in
the file changes before ``finish`` runs, so a cancelled job leaves the file as it was.
"""
from __future__ import annotations

import time

import bpy

from ..core.errors import MocapError
from ..core.progress import Progress

__all__ = ["JobRunner", "ModalJobOperator"]


class JobRunner:
    def __init__(self, job):
        self._job = job
        self.progress: Progress | None = None
        self.done = False
        self.result = None

    def step(self, budget_s: float = 0.05) -> bool:
        """Advance for about ``budget_s`` seconds; True once the job has finished."""
        t_end = time.perf_counter() + budget_s
        while not self.done:
            try:
                self.progress = next(self._job)
            except StopIteration as stop:
                self.result, self.done = stop.value, True
                break
            if time.perf_counter() >= t_end:
                break
        return self.done

    def run_blocking(self):
        while not self.step(1.0):
            pass
        return self.result

    def cancel(self) -> None:
        self._job.close()


class ModalJobOperator:
    """Mixin for operators that run a core job (see module docstring)."""

    _runner: JobRunner | None = None
    _timer = None

    def make_job(self, context):  # pragma: no cover - abstract
        raise NotImplementedError

    def finish(self, context, result) -> set[str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def execute(self, context):
        try:
            runner = JobRunner(self.make_job(context))
            if bpy.app.background or context.window is None:
                return self.finish(context, runner.run_blocking())
        except MocapError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._runner = runner
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.02, window=context.window)
        wm.progress_begin(0, 1000)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _end(self, context) -> None:
        wm = context.window_manager
        wm.progress_end()
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        context.workspace.status_text_set(None)

    def modal(self, context, event):
        if event.type == "ESC":
            self._runner.cancel()
            self._end(context)
            self.report({"WARNING"}, "Cancelled; nothing was changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            done = self._runner.step(0.05)
        except MocapError as exc:
            self._end(context)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        p = self._runner.progress
        if p is not None:
            context.window_manager.progress_update(int(1000 * p.fraction))
            context.workspace.status_text_set(f"DepthMocap: {p.stage} {p.done}/{p.total} (Esc to cancel)")
        if not done:
            return {"RUNNING_MODAL"}
        self._end(context)
        try:
            return self.finish(context, self._runner.result)
        except MocapError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
