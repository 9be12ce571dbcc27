"""User-facing errors: one line, naming the file, the key and what is allowed."""


class InputError(Exception):
    """Bad user input (file, key or value). The CLI prints it as one line and exits with code 2.

    Args:
        source: the file (or "command line") the value came from.
        key: dotted key of the offending value, e.g. "cylinder.knee.bore".
        message: what is wrong and the allowed range.
    """

    def __init__(self, source, key, message):
        self.source = str(source)
        self.key = str(key)
        self.message = str(message)
        super().__init__(self.oneline())

    def oneline(self):
        return f"{self.source}: {self.key}: {self.message}"


class SimulationDiverged(RuntimeError):
    """A state became non-finite or left its physical bounds.

    Attributes: time_s, state (name), drive (cylinder name or None), value.
    """

    def __init__(self, time_s, state, value, drive=None, reason=""):
        self.time_s = float(time_s)
        self.state = state
        self.drive = drive
        self.value = float(value)
        self.reason = reason
        where = f" of {drive}" if drive else ""
        super().__init__(f"simulation diverged at t = {self.time_s:.6f} s: state {state}{where} = {self.value:.6g} ({reason})")


def read_toml(path, what="file"):
    """Parse a TOML file; a missing or unreadable file, text that is not UTF-8 or bad syntax is an InputError
    naming the file."""
    import tomllib
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "<file>", f"{what} not found" + (" (it is a directory)" if path.is_dir() else ""))
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(path, "<file>", f"{what} cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, "<file>", f"{what} is not UTF-8 text (byte {exc.start}: {exc.reason}); "
                         "TOML files must be UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, "<toml>", f"not valid TOML: {exc}") from None
