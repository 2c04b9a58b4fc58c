"""A user's predictor or controller that raised mid-run, named: which one, in which method, at what time.

The python engine calls a plugin's methods from the nodes' own ticks.  When one raises, the loop ends the run
at that step (the rows before it are kept and written, as a diverged run's are) and the run's metrics say who
raised what.  The culprit is read off the exception's traceback, so the loop pays nothing per call for it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class PluginRaised:
    """What a plugin raised, where: ``metrics.json``'s ``plugin_error``."""

    role: str  # "predictor" or "controller"
    name: str | None  # the predictor's name; None for the controller
    class_path: str  # "package.module:Class", as the scenario names it
    method: str  # the plugin's own method (or property) that raised
    t: float  # the simulated time of the step it raised in [s]
    exception: str  # its type's name, "ValueError"
    text: str  # what it said

    def message(self) -> str:
        who = f"{self.role} {self.name!r}" if self.name is not None else self.role
        return (f"{who} (`{self.class_path}`) raised {self.exception} at t = {self.t:.3f} s in `{self.method}`"
                + (f": {self.text}" if self.text else ""))

    def as_dict(self) -> dict:
        return asdict(self) | {"message": self.message()}


def plugins_of(cloud) -> dict[int, tuple[str, str | None, object]]:
    """The cloud's plugin objects by id: (role, name, object)."""
    from cloud_node.controllers import TrackingController  # only once something raised: the CLI imports this module

    found = {id(p): ("predictor", p.name, p) for p in cloud.others}
    if not isinstance(cloud.controller, TrackingController):
        found[id(cloud.controller)] = ("controller", None, cloud.controller)
    return found


def blame(exc: BaseException, cloud, t: float) -> PluginRaised | None:
    """The plugin of ``cloud`` whose method raised ``exc`` (the outermost of its frames in the traceback), or None
    when no plugin's code raised it (then it is delaylab's own error, and goes on as a traceback)."""
    plugins = plugins_of(cloud)
    tb = exc.__traceback__
    while tb is not None:
        frame = tb.tb_frame
        me = frame.f_locals.get("self")
        if me is not None and id(me) in plugins:
            role, name, obj = plugins[id(me)]
            cls = type(obj)
            return PluginRaised(role, name, f"{cls.__module__}:{cls.__qualname__}", frame.f_code.co_name, float(t),
                                type(exc).__name__, str(exc))
        tb = tb.tb_next
    return None


class PluginFailed(Exception):
    """A plugin raised before the run's first step (in ``reset``): there is no row to keep."""

    def __init__(self, raised: PluginRaised):
        super().__init__(raised.message())
        self.raised = raised


def failing_step(exc: BaseException, loop) -> tuple[int, float]:
    """(step, time) of the python loop's step that ``exc`` left: read off the loop's own frame in the traceback."""
    tb = exc.__traceback__
    while tb is not None:
        frame = tb.tb_frame
        if frame.f_code.co_name == "run_block" and frame.f_locals.get("self") is loop:
            return int(frame.f_locals["k"]), float(frame.f_locals["now"])
        tb = tb.tb_next
    raise exc
