"""Errors RAF raises for bad input and failed runs. Each names the file/key and what was expected."""


class RafError(Exception):
    """Base class: a RAF error is a user-facing message, not a traceback to debug."""


class ConfigError(RafError):
    """A scene/config value is missing, unknown or of the wrong kind (names the key)."""


class AssetError(RafError):
    """An input asset file is unreadable, malformed or not what the scene says it is."""


class StaticWorldError(RafError):
    """The static collision mesh could not be made watertight or is otherwise unusable."""


class SimulationBlowUp(RafError):
    """A solver produced non-finite or runaway state; names the solver and the step."""

    def __init__(self, solver: str, step: int, time_s: float, detail: str):
        self.solver, self.step, self.time_s, self.detail = solver, step, time_s, detail
        super().__init__(f"{solver}: numerical blow-up detected at step {step} (t = {time_s:.4f} s): {detail}")
