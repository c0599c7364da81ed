"""The dashboard's controls: exact typed values beside fine log sliders, and the debouncer of the plots.

:class:`_SliderControls` (a mixin of :class:`~.view.Dashboard`) makes the ``FloatText`` that holds the value used,
exactly as typed, and the log slider beside it; it keeps the two in step without letting the front end's echo of
a slider (snapped, or stale) overwrite a typed value.  :class:`_Debouncer` calls the plot update once after the
last of a burst of control changes.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable, Optional

try:  # the widgets need ipywidgets; the pure functions of the dashboard do not
    import ipywidgets as _w
except ImportError:  # pragma: no cover
    _w = None

__all__ = ["SLIDER_DECADES"]

#: decades spanned by the log slider beside epsilon, tau and eta (centred on the typed value; ~150 px of track, so a
#: 25 px drag changes the value by a factor under 1.6, tests/test_browser.py)
SLIDER_DECADES = 1.0
#: seconds after the kernel moved a slider during which a different value from the front end is a stale echo
_ECHO_S = 0.75


class _Debouncer:
    """Call ``fn`` once, ``delay`` seconds after the last :meth:`__call__` (synchronously when ``delay <= 0``)."""

    def __init__(self, fn: Callable[[], None], delay: float):
        self.fn = fn
        self.delay = float(delay)
        self._timer: Optional[threading.Timer] = None
        self._lock = threading.Lock()
        self.pending = False

    def __call__(self):
        if self.delay <= 0:
            self.fn()
            return
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            self.pending = True
            self._timer = threading.Timer(self.delay, self._fire)
            self._timer.daemon = True
            self._timer.start()

    def _fire(self):
        with self._lock:
            self.pending = False
        self.fn()

    def flush(self):
        """Run a pending call now, or wait for a running one to finish (tests, notebooks and scripts use this
        instead of sleeping; it also keeps a worker thread from being cut off at interpreter exit)."""
        with self._lock:
            pending, timer = self.pending, self._timer
            if timer is not None:
                timer.cancel()
            self._timer = None
            self.pending = False
        if timer is not None and timer is not threading.current_thread():
            timer.join()
        if pending:
            self.fn()


class _SliderControls:
    """The exact-value controls with their log sliders (``self.sliders``, ``self.controls``, ``self._syncing``,
    ``self._slider_set_at`` and ``self._on_change`` come from :class:`~.view.Dashboard`)."""

    def _exact(self, name, desc, value, decades=SLIDER_DECADES / 2):
        """A FloatText holding the exact value of ``name`` and, in :attr:`sliders`, the fine log slider beside it."""
        w = _w
        # the value used is the FloatText's, exactly as typed; the log slider beside it (no readout, its range
        # SLIDER_DECADES around the typed value, 1000 steps) moves it in 4-significant-digit steps
        value = float(value)
        text = w.FloatText(value=value, layout=w.Layout(width="140px"), continuous_update=False)
        lv = math.log10(value) if value > 0 else 0.0
        sl = w.FloatLogSlider(
            value=value,
            base=10,
            min=lv - decades,
            max=lv + decades,
            step=2 * decades / 1000,
            description=desc,
            readout=False,
            continuous_update=True,
            layout=w.Layout(width="260px"),
            style={"description_width": "96px"},
        )
        sl.add_class(f"sab-slider-{name.replace('_', '-')}")
        text.add_class(f"sab-text-{name.replace('_', '-')}")
        self.sliders[name] = sl
        sl.observe(lambda ch, n=name: self._on_slider(n, ch), names="value")
        return text

    def _on_slider(self, name, change):
        """A drag of the log slider beside ``name``: the exact value becomes the slider's, to 4 significant digits."""
        if self._syncing:
            return
        sl, cur = self.sliders[name], self.controls[name].value
        new = float(change["new"])
        if sl.disabled or not (new > 0 and math.isfinite(new)):
            return
        if cur and cur > 0 and abs(math.log10(new) - math.log10(cur)) <= sl.step:
            return  # the front end echoing (snapping) the value it was given: the typed value stays
        if time.monotonic() - self._slider_set_at.get(name, -1e9) < _ECHO_S:
            # a stale value the front end sent before it saw the one the kernel set: put the slider back
            self._set_slider(name, cur)
            return
        v = float(f"{new:.4g}")
        self._syncing = True
        try:
            self.controls[name].value = v
        finally:
            self._syncing = False
        self._on_change({"owner": self.controls[name], "new": v, "name": "value"})

    def _set_slider(self, name, value, recentre=False):
        """Move the slider beside ``name`` to ``value`` (its range re-centred on it when asked or when outside)."""
        sl = self.sliders[name]
        value = float(value)
        if not (value > 0 and math.isfinite(value)):
            return
        lv = math.log10(value)
        self._slider_set_at[name] = time.monotonic()
        self._syncing = True
        try:
            with sl.hold_sync():  # range and value in one message: the front end never clamps a stale value
                self._move_slider(sl, lv, value, recentre)
        finally:
            self._syncing = False

    @staticmethod
    def _move_slider(sl, lv, value, recentre):
        if recentre or not (sl.min <= lv <= sl.max):
            half = (sl.max - sl.min) / 2
            if lv - half < sl.min:  # lower min first, so that the current value is never clamped
                sl.min = lv - half
                sl.max = lv + half
            else:
                sl.max = lv + half
                sl.min = lv - half
        sl.value = value
