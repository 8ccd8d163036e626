"""Central's persisted state: what a restarted central resumes from.

Central writes, a few times a second and atomically (a temporary file, then ``os.replace``),
``<fifo-dir>/central.state.json``: the set-point in force, the reference it was tracking, the
last command it sent and the monotonic time (one clock on one host, so a restarted process
can judge the file's age). A central that starts and finds the file fresh (written less than
``max_age_s`` ago) resumes from it: the set-point stays the saved one (no reference script
replayed from its start, no reference latched to wherever the head has sunk meanwhile), and
the controller starts from the current the valves apply now, so the command does not jump,
and on the plant gain and speed ``lqi``'s refit had adopted (saved with the model's
fingerprint; on another model, or under a commissioning check, it starts from the model as
it is). A model field that is not usable drops only the refit's figures, and says why.
A stale, missing, unsafe or unreadable file is not resumed from: central starts afresh and
says why. The file is checked like the pipes (a regular file, not a symlink, owned by this
user, not writable by others) and created ``0600``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import stat
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from ..errors import SetpointRefused
from ..status import write_atomic
from .core import CentralCore, Tick

__all__ = ["SavedState", "StateKeeper", "state_path", "save_state", "load_state"]

log = logging.getLogger(__name__)

#: the file's name in the pipe directory
NAME = "central.state.json"


@dataclass(frozen=True, slots=True)
class SavedState:
    """t_mono : float, s, monotonic time of the write;  setpoint_mm : the set-point in force;
    track_mm : float or None, the reference the controller tracked;  u_mA : the last command
    sent, mA;  controller : its name;  model_gain : float or None, the plant's gain over the
    model's that ``lqi``'s refit adopted (None: no refit in charge);  model_id : the
    fingerprint of the model that gain is relative to ('' with none);  model_speed : float or
    None, the factor of that model's time constants the refit adopted;  model_refused : why
    the file's model fields were not usable ('' when they were: then only they are dropped,
    the rest of the state is resumed)."""

    t_mono: float
    setpoint_mm: float
    track_mm: float | None
    u_mA: float
    controller: str
    model_gain: float | None = None
    model_id: str = ""
    model_speed: float | None = None
    model_refused: str = ""


def state_path(fifo_dir: str | os.PathLike) -> Path:
    """Where central keeps its state in ``fifo_dir``."""
    return Path(fifo_dir) / NAME


def save_state(path: Path, state: SavedState) -> None:
    """Write ``state`` atomically (``0600``). Raises OSError; the caller counts and logs."""
    write_atomic(path, json.dumps(asdict(state)), mode=0o600)


def load_state(path: Path, *, now: float, max_age_s: float) -> tuple[SavedState | None, str]:
    """``(state, '')`` if ``path`` holds a safe, valid state written less than ``max_age_s``
    ago (monotonic ``now``), else ``(None, why not)``."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None, f"{path}: no saved state"
    except OSError as exc:
        return None, f"{path}: cannot read ({exc.strerror or exc})"
    if not stat.S_ISREG(st.st_mode):
        return None, f"{path}: not a regular file (a symlink or another kind): refused"
    if st.st_uid != os.geteuid():
        return None, f"{path}: owned by uid {st.st_uid}, not this user ({os.geteuid()}): refused"
    if st.st_mode & stat.S_IWOTH:
        return None, f"{path}: writable by others: refused"
    try:
        d = json.loads(path.read_text())
        s = SavedState(
            t_mono=float(d["t_mono"]),
            setpoint_mm=float(d["setpoint_mm"]),
            track_mm=None if d.get("track_mm") is None else float(d["track_mm"]),
            u_mA=float(d["u_mA"]),
            controller=str(d["controller"]),
            **_model_fields(d),
        )
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return None, f"{path}: not a valid state ({type(exc).__name__}: {exc})"
    numbers = (s.t_mono, s.setpoint_mm, s.u_mA) + (() if s.track_mm is None else (s.track_mm,))
    if not all(math.isfinite(v) for v in numbers):
        return None, f"{path}: not a valid state (a value is not finite)"
    age = now - s.t_mono
    if not 0.0 <= age <= max_age_s:
        return None, f"{path}: written {age:.1f} s ago, not within {max_age_s:g} s: stale"
    return s, ""


def _model_fields(d: dict) -> dict:
    """The saved state's model fields (``model_gain``, ``model_speed``: numbers > 0 or
    absent; ``model_id``: a string), or, when one is not usable, none of them and why
    (``model_refused``): a bad refit figure drops only itself, never the set-point."""
    out: dict = {"model_id": d.get("model_id", "")}
    if not isinstance(out["model_id"], str):
        return {"model_refused": f"model_id {out['model_id']!r} is not a string"}
    for name in ("model_gain", "model_speed"):
        v = d.get(name)
        ok = v is None or (
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        )
        if not ok:
            return {"model_refused": f"{name} {v!r} is not a number > 0"}
        out[name] = None if v is None else float(v)
    return out


class StateKeeper:
    """The central process's side of the file: resume at start, save while tracking, forget on
    a clean stop. Nothing here stops the control loop: a write that fails is counted and logged.

    Parameters
    ----------
    fifo_dir : the pipe directory (the file lives there)
    max_age_s : float, s, how old a saved state may be and still be resumed from
    controller : the controller's name, saved with the state

    Attributes
    ----------
    resumed : how this central started: from a saved state, or why not (for the status file)
    errors : writes that failed
    """

    def __init__(self, fifo_dir: str | os.PathLike, *, max_age_s: float, controller: str) -> None:
        self.fifo_dir = fifo_dir
        self.path = state_path(fifo_dir)
        self.max_age_s = float(max_age_s)
        self.controller = controller
        self.resumed = ""
        self.errors = 0
        self._due = -math.inf

    def resume(
        self, core: CentralCore, now: float, *, applied_mA: Callable[[], float | None]
    ) -> None:
        """Resume ``core`` from the saved state if it is fresh: the saved set-point, the
        controller starting from the current the actuator applies now.

        applied_mA : called only when there is a fresh state to resume: float or None, mA,
            signed (inlet − outlet), what the actuator's newest frame says it applies; None
            when no fresh frame came. A central that has just
            started has been silent longer than the actuator's watchdog (a process start
            takes longer), so with no frame the valves are taken as closed (0 mA), never as
            the last command saved: that may be far from what the valves have now.
        """
        saved, why = load_state(self.path, now=now, max_age_s=self.max_age_s)
        if saved is None:
            self.resumed = f"started afresh: {why}"
            log.info("%s", self.resumed)
            return
        applied = applied_mA()
        if applied is not None and math.isfinite(applied):
            u0, source = float(applied), "the actuator's applied current"
        else:
            u0, source = 0.0, "no actuator frame: its watchdog has closed the valves"
        try:
            v = core.resume(saved.setpoint_mm, u0_mA=u0)
        except SetpointRefused as exc:
            self.resumed = f"started afresh: the saved state's {exc}"
            log.warning("%s", self.resumed)
            return
        gain = f"; the saved model not resumed (the file's {saved.model_refused})"
        if not saved.model_refused:
            gain = ""
        g = 1.0 if saved.model_gain is None else saved.model_gain
        f = 1.0 if saved.model_speed is None else saved.model_speed
        if g != 1.0 or f != 1.0:
            why = core.resume_gain(g, saved.model_id, u0_mA=u0, model_speed=f)
            model = f"model gain ×{g:.2f}, speed ×{f:g}"
            gain = f"; the saved {model} not resumed ({why})" if why else f"; the refitted {model}"
        self.resumed = (
            f"resumed a state saved {now - saved.t_mono:.1f} s ago: set-point "
            f"{v:g} mm, starting from {u0:.1f} mA ({source}){gain}"
        )
        log.warning("%s", self.resumed)

    def save(self, now: float, tick: Tick, core: CentralCore | None = None) -> None:
        """The state a restarted central resumes from, five times a second while tracking;
        with ``core``, the gain and speed its refit adopted (:meth:`CentralCore.model_gain`,
        :meth:`CentralCore.model_speed`) and the model's fingerprint too (none without a
        fingerprint: a gain is only valid against its model)."""
        if tick.mode != "track" or now < self._due:
            return
        self._due = now + 0.2
        gain = None if core is None else core.model_gain()
        speed = None if core is None else core.model_speed()
        model_id = None if core is None or gain is None else core.model_id()
        state = SavedState(
            now,
            tick.ref_mm,
            tick.track_mm,
            tick.u_mA,
            self.controller,
            model_gain=gain if model_id else None,
            model_id=model_id or "",
            model_speed=speed if model_id else None,
        )
        try:
            save_state(self.path, state)
        except OSError as exc:  # a state that cannot be saved must not stop the control loop
            self.errors += 1
            if self.errors == 1 or self.errors % 100 == 0:
                log.warning(
                    "state file %s: cannot write (%s); %d failure(s)",
                    self.path,
                    exc.strerror or exc,
                    self.errors,
                )

    def forget(self) -> None:
        """A clean stop: remove the file, so the next central starts afresh."""
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
