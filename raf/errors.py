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


class RunDirError(RafError):
    """A run directory is owned by another process, or holds a run and neither overwrite nor resume was asked for."""


class OutputError(RafError):
    """An output could not be written: the disk is full, a path is not writable, or an output process died."""


class MissingExtraError(ConfigError):
    """A scene needs an optional dependency that is not installed; names the pip extra that brings it."""


class RunInterrupted(RafError):
    """The run was stopped by a signal at a frame boundary; its outputs up to that frame are complete."""

    def __init__(self, signal_name: str, step: int, time_s: float):
        self.signal_name, self.step, self.time_s = signal_name, step, time_s
        super().__init__(f"interrupted by {signal_name} after frame {step} (t = {time_s:.4f} s); "
                         "outputs are complete up to that frame")
