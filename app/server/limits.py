"""What every GUI control accepts, declared once, and the check the server makes on every value a tab sends.

Each control of the dashboard is built from one frozen spec below (label, range, step, options,
length), and :class:`GuiGuard` checks every update a browser tab sends against the same spec *before*
viser applies it: a number must be a finite number inside its range (an integer where the control
counts), a choice one of the options the server offered, a text a string within its length, a
checkbox a boolean, a button press ``True``. A tab may change a control's value and nothing else (the
browser never sends anything else; a script could send ``max`` or ``options``), and not the value of
a disabled control or of one the server alone fills (a progress bar). Whatever fails is refused: a
notification in that tab, its control set back to the server's value, and no change anywhere.

Ranges that depend on the open recording (its frame count, its duration) are passed to
:meth:`GuiGuard.watch` as functions of the tab's state. The callbacks check again where a value is
used (:meth:`GuiGuard.value`), so a value set before a recording changed is still checked against the
recording it is applied to.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from app.server.errors import DashboardError
from app.server.playback import SPEED_MAX, SPEED_MIN
from app.server.tabs import VIEWS, ClientState
from app.server.text import plain

if TYPE_CHECKING:
    import viser

log = logging.getLogger("handover_studio.server")


class GuiValueError(DashboardError):
    """A value a tab sent that its control does not accept (names the control, the value and the limit)."""


def _shown(value: Any) -> str:
    return plain(repr(value), 60)


@dataclass(frozen=True)
class Number:
    """A number input or slider. ``max=None``: the range's top comes from the tab's state (see ``watch``)."""

    label: str
    min: float
    max: float | None
    step: float
    initial: float
    integer: bool = False
    hint: str | None = None

    def check(self, value: Any, *, lo: float | None = None, hi: float | None = None) -> Any:
        """``value`` as an ``int`` (``integer``) or ``float``; :class:`GuiValueError` when it is not one."""
        lo = self.min if lo is None else lo
        hi = self.max if hi is None else hi
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise GuiValueError(f"{self.label}: {_shown(value)} is not a number")
        if isinstance(value, float) and not math.isfinite(value):
            raise GuiValueError(f"{self.label}: {_shown(value)} is not a finite number")
        if self.integer and value != int(value):
            raise GuiValueError(f"{self.label}: {_shown(value)} is not a whole number")
        if value < lo or (hi is not None and value > hi):
            top = "" if hi is None else f"{hi:g}"
            raise GuiValueError(f"{self.label}: {_shown(value)} is outside {lo:g}..{top}")
        return int(value) if self.integer else float(value)

    def _typed(self, x: float) -> Any:
        return int(x) if self.integer else float(x)

    def add(self, gui: viser.GuiApi, *, max: float | None = None, **kw: Any) -> Any:
        top = self.max if max is None else max
        return gui.add_number(
            self.label,
            initial_value=self._typed(self.initial),
            min=self._typed(self.min),
            max=None if top is None else self._typed(top),
            step=self._typed(self.step),
            hint=kw.pop("hint", self.hint),
            **kw,
        )

    def add_slider(self, gui: viser.GuiApi, *, max: float | None = None, **kw: Any) -> Any:
        top = self.max if max is None else max
        assert top is not None, f"{self.label}: a slider needs a top"
        return gui.add_slider(
            self.label,
            min=self._typed(self.min),
            max=self._typed(top),
            step=self._typed(self.step),
            initial_value=self._typed(self.initial),
            hint=kw.pop("hint", self.hint),
            **kw,
        )


@dataclass(frozen=True)
class Choice:
    """A dropdown or button group. ``options=()``: the options the server last gave the control."""

    label: str
    options: tuple[str, ...] = ()
    initial: str | None = None
    hint: str | None = None

    def check(self, value: Any, *, options: Sequence[str] | None = None) -> str:
        valid = tuple(self.options if options is None else options)
        if not isinstance(value, str) or value not in valid:
            some = ", ".join(plain(o, 40) for o in valid[:6]) + (", …" if len(valid) > 6 else "")
            raise GuiValueError(f"{self.label}: {_shown(value)} is not one of its options ({some})")
        return value

    def add_dropdown(self, gui: viser.GuiApi, options: Sequence[str] | None = None, **kw: Any) -> Any:
        opts = tuple(self.options if options is None else options)
        initial = kw.pop("initial_value", self.initial if self.initial in opts else opts[0])
        return gui.add_dropdown(self.label, opts, initial_value=initial, hint=kw.pop("hint", self.hint), **kw)

    def add_buttons(self, gui: viser.GuiApi, options: Sequence[str] | None = None, **kw: Any) -> Any:
        opts = tuple(self.options if options is None else options)
        return gui.add_button_group(self.label, opts, hint=kw.pop("hint", self.hint), **kw)


@dataclass(frozen=True)
class Text:
    """A text input of at most ``max_len`` characters."""

    label: str
    max_len: int
    initial: str = ""
    multiline: bool = False
    hint: str | None = None

    def check(self, value: Any) -> str:
        if not isinstance(value, str):
            raise GuiValueError(f"{self.label}: {_shown(value)} is not text")
        if len(value) > self.max_len:
            raise GuiValueError(f"{self.label}: {len(value)} characters, more than its {self.max_len}")
        return value

    def add(self, gui: viser.GuiApi, initial: str | None = None, **kw: Any) -> Any:
        value = self.initial if initial is None else initial
        return gui.add_text(
            self.label,
            initial_value=value[: self.max_len],
            multiline=self.multiline,
            hint=kw.pop("hint", self.hint),
            **kw,
        )


@dataclass(frozen=True)
class Flag:
    """A checkbox: ``True`` or ``False``, nothing else."""

    label: str
    initial: bool = False
    hint: str | None = None

    def check(self, value: Any) -> bool:
        if not isinstance(value, bool):
            raise GuiValueError(f"{self.label}: {_shown(value)} is not true or false")
        return value

    def add(self, gui: viser.GuiApi, initial: bool | None = None, **kw: Any) -> Any:
        value = self.initial if initial is None else initial
        return gui.add_checkbox(self.label, initial_value=bool(value), hint=kw.pop("hint", self.hint), **kw)


@dataclass(frozen=True)
class Button:
    """A button: a press is ``True``."""

    label: str

    def check(self, value: Any) -> bool:
        if value is not True:
            raise GuiValueError(f"{self.label}: a press is true, not {_shown(value)}")
        return True


@dataclass(frozen=True)
class ServerOnly:
    """A control only the server sets (a progress bar): a tab may not change it."""

    label: str

    def check(self, value: Any) -> Any:
        raise GuiValueError(f"{self.label}: set by the server only")


Spec = Number | Choice | Text | Flag | Button | ServerOnly


# --------------------------------------------------------------------------------------------------
# The dashboard's controls
# --------------------------------------------------------------------------------------------------

# Playback
TRANSPORT = Choice(
    "Transport", ("−10", "−1", "Play", "Pause", "+1", "+10"), hint="Space play/pause · D/F ±1 · C/V ±10"
)
FRAME = Number("Frame", 0, None, 1, 0, integer=True, hint="Scrub through the recording")  # top: last frame
SPEED = Number("Speed ×", SPEED_MIN, SPEED_MAX, 0.1, 1.0)
JUMP_TIME = Number("Jump to time (s)", 0.0, None, 0.001, 0.0, hint="Enter to jump")  # top: the duration
JUMP_FRAME = Number("Jump to frame", 0, None, 1, 0, integer=True, hint="Enter to jump")  # top: last frame
LOOP = Flag("Loop", True)

# Recording
RECORDING = Choice("Recording")  # the folder's recordings, as the picker lists them
OPEN_PATH = Text("Open path", 1024)
ROLE_TOPIC = Choice("")  # one per stream role: (auto), (none) or one of the recording's topics

# View
VIEW = Choice("View", VIEWS)
UNDISTORT = Flag("De-fisheye", hint="show the rectified (pinhole) image")
ALL_OVERLAYS = Flag("All overlays", True, hint="off: the bare frame (fastest)")

# Pipelines: parameters come from each pipeline's config dataclass (see pipeline_param)
PARAM_TEXT_LEN = 1024
PARAM_SCALE = 100.0  # a number parameter stays within PARAM_SCALE times its default (at least PARAM_FLOOR)
PARAM_FLOOR = 100.0

# Labels
TRACK = Choice("Track", hint="the object being labelled")  # the recording's track ids
EDIT = Choice("Edit", ("New (N)", "Key (K)", "Delete"))
ABSENT = Flag("Absent (O)", hint="the object is outside the view on this frame")
COVER = Number(
    "Visible eighths", 0, 8, 1, 8, integer=True, hint="GOT-10k cover: 8 = fully visible, less = occluded"
)
COPY_FORWARD = Number("Copy forward frames", 1, 1000, 1, 1, integer=True)
HISTORY = Choice("History", ("Undo", "Redo", "Copy fwd", "Accept (A)"))
PROPAGATOR = Choice("Tracker", ("fast", "nanotrack", "csrt", "kcf"), "fast")
DIRECTION = Choice("Direction", ("forward", "backward"), "forward")
SPAN = Number("Frames", 1, 100_000, 1, 100, integer=True)
EXPORT_FORMAT = Choice("Format", ("got10k", "mot", "coco", "cvat", "mcap"), "got10k")

# Scores
RATER = Text("Rater", 100)
WHOLE = Flag("Whole recording", True, hint="untick to score a frame span of it")
SPAN_START = Number("Span start", 0, None, 1, 0, integer=True)  # top: last frame
SPAN_END = Number("Span end", 0, None, 1, 0, integer=True)
SPAN_FROM = Choice("Span from", ("start = this frame", "end = this frame"))
SCORE = Choice(
    "",  # one per attribute ("Height score", ...)
    ("not scored", "1 right", "0.75 one minor deviation", "0.5 two minor", "0.25 three minor", "0 wrong"),
    "not scored",
)
NOTE = Text("Note", 2000, multiline=True)
TRIAL_ATTRIBUTE = Text("", 200, hint="prefilled from the recording's scenario metadata")
SCORE_DOWNLOAD = Choice("Download", ("scores.csv", "summary.csv", "fig5.png"))


def pipeline_param(kind: str, name: str, default: Any, choices: Sequence[str] = ()) -> Spec:
    """The spec of one pipeline parameter. The config dataclasses declare no ranges, so a number keeps
    its default's sign and stays within ``PARAM_SCALE`` times its size (at least ``PARAM_FLOOR``)."""
    if kind == "choice":
        return Choice(name, tuple(choices), str(default))
    if kind == "bool":
        return Flag(name, bool(default))
    if kind in ("int", "float"):
        d = float(default)
        top = max(abs(d) * PARAM_SCALE, PARAM_FLOOR)
        lo = 0.0 if d >= 0 else -top
        if kind == "int":
            return Number(name, int(lo), int(top), 1, int(default), integer=True)
        step = 10 ** math.floor(math.log10(abs(d))) / 10 if d else 0.01
        return Number(name, lo, top, step, d)
    return Text(name, PARAM_TEXT_LEN, str(default))


# --------------------------------------------------------------------------------------------------
# The check
# --------------------------------------------------------------------------------------------------

Bound = Callable[[], Any]


@dataclass
class _Watched:
    spec: Spec
    handle: Any
    lo: Bound | None = None
    hi: Bound | None = None
    options: Bound | None = None

    def check(self, value: Any) -> Any:
        s = self.spec
        if isinstance(s, Number):
            return s.check(
                value,
                lo=None if self.lo is None else self.lo(),
                hi=None if self.hi is None else self.hi(),
            )
        if isinstance(s, Choice):
            opts = self.options() if self.options is not None else (s.options or tuple(self.handle.options))
            return s.check(value, options=opts)
        return s.check(value)


class GuiGuard:
    """One tab's gate in front of viser's handling of its GUI updates (see the module docstring).

    Installed once per tab before its controls are built (``main`` does it on connect); every input
    control must be :meth:`watch`-ed, or the tab cannot change it.
    """

    def __init__(self, client: viser.ClientHandle, notify: Callable[[str, str], None]) -> None:
        from viser import _messages

        self.client = client
        self.notify = notify
        self.refused: list[str] = []  # every refusal, newest last (tests read it)
        self._watched: dict[str, _Watched] = {}
        self._msg = _messages
        conn = client._websock_connection
        handler = client.gui._handle_gui_updates
        handlers = conn._incoming_handlers.get(_messages.GuiUpdateMessage, [])
        if handler not in handlers:
            raise RuntimeError("viser's GUI update handler was not found: the GUI guard cannot be installed")
        conn.unregister_handler(_messages.GuiUpdateMessage, handler)
        conn.register_handler(_messages.GuiUpdateMessage, self._on_update)
        self._viser_handler: Any = handler

    # ---- declaring ----------------------------------------------------------------------------
    def watch(
        self,
        handle: Any,
        spec: Spec,
        *,
        lo: Bound | None = None,
        hi: Bound | None = None,
        options: Bound | None = None,
    ) -> Any:
        """Check every value a tab sends for ``handle`` against ``spec`` (``lo`` / ``hi`` / ``options``:
        the tab's current range or options, for those that depend on its recording). Returns ``handle``."""
        self._watched[handle._impl.uuid] = _Watched(spec, handle, lo, hi, options)
        return handle

    def watching(self, handle: Any) -> bool:
        return handle._impl.uuid in self._watched

    def check(self, handle: Any, value: Any) -> Any:
        """``value`` checked as ``handle``'s spec says (:class:`GuiValueError` when refused)."""
        w = self._watched.get(handle._impl.uuid)
        if w is None:
            raise GuiValueError(f"{plain(getattr(handle, 'label', '?'))}: no limits declared for it")
        return w.check(value)

    def value(self, handle: Any) -> Any:
        """The control's current value, checked again where it is used; refused values are notified."""
        return self.check(handle, handle.value)

    # ---- the gate ---------------------------------------------------------------------------------
    def admit(self, uuid: str, updates: dict[str, Any]) -> None:
        """Raise :class:`GuiValueError` unless the update ``{prop: value}`` for control ``uuid`` is accepted."""
        handle = self.client.gui._gui_input_handle_from_uuid.get(uuid)
        if handle is None:
            return  # not a control of this tab (removed meanwhile): viser ignores it
        label = plain(getattr(handle, "label", None) or self._label_of(uuid), 80)
        other = sorted(k for k in updates if k != "value")
        if other:
            raise GuiValueError(
                f"{label}: a tab may change its value only, not {plain(', '.join(map(str, other)), 80)}"
            )
        if "value" not in updates:
            raise GuiValueError(f"{label}: an update without a value")
        w = self._watched.get(uuid)
        if w is None:
            raise GuiValueError(f"{label}: no limits declared for it")
        if getattr(handle, "disabled", False):
            raise GuiValueError(f"{label}: disabled")
        w.check(updates["value"])

    def _label_of(self, uuid: str) -> str:
        w = self._watched.get(uuid)
        return w.spec.label if w is not None else "control"

    async def _on_update(self, client_id: Any, message: Any) -> None:
        try:
            self.admit(message.uuid, dict(message.updates))
        except GuiValueError as e:
            self._refuse(message.uuid, e)
            return
        except Exception as e:  # a check that fails on odd input is a refusal, never a traceback
            self._refuse(message.uuid, GuiValueError(f"{type(e).__name__}: {e}"))
            return
        await self._viser_handler(client_id, message)

    def _refuse(self, uuid: str, error: GuiValueError) -> None:
        msg = str(error)
        self.refused.append(msg)
        del self.refused[:-200]
        log.warning("refused a GUI value: %s", msg)
        self.notify("Refused", msg)
        handle = self.client.gui._gui_input_handle_from_uuid.get(uuid)
        if handle is not None and not handle._impl.is_button:
            # the tab already shows what it sent: put the server's value back
            self.client._websock_connection.queue_message(
                self._msg.GuiUpdateMessage(uuid, {"value": handle._impl.value})
            )


def guard_of(cs: ClientState) -> GuiGuard:
    """The tab's guard (installed on first use when ``main`` did not install it yet)."""
    g: GuiGuard | None = cs.extras.get("gui_guard")
    if g is None:
        with cs.lock:
            g = cs.extras.get("gui_guard")
            if g is None:
                g = GuiGuard(cs.client, lambda title, body: cs.notify(title, body, color="yellow"))
                cs.extras["gui_guard"] = g
    return g


def checked(cs: ClientState, handle: Any) -> Any:
    """``handle``'s value checked where it is used; ``None`` (and a notification) when refused."""
    try:
        return guard_of(cs).value(handle)
    except GuiValueError as e:
        cs.notify("Refused", str(e), color="yellow")
        return None
