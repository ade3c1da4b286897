"""The files orbit-env's commands read and write: bounded reads, writes that cannot destroy.

* **Reading** (:func:`read_text_file`, :func:`parse_yaml`): only regular files (a FIFO, a device
  or a link to one would block or never end), at most :data:`MAX_INPUT_BYTES`, UTF-8; YAML
  without aliases (an alias bomb expands exponentially, and so would an error message quoting
  it) and nested at most :data:`MAX_NESTING` deep.
* **Writing** (:func:`check_output_file`, :func:`write_text_atomically`): a path that is a regular
  file or new; a symlink is written through (its target is replaced, the link stays); a directory,
  device, FIFO or socket is refused before any work. The text goes to a temporary file beside the
  target, renamed over it, so a killed run never leaves half a file.

Every refusal is the caller's ``ValueError`` subclass (``error=``; :class:`FileError` by default)
naming the path and what is allowed.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from orbit_env.errors import OrbitEnvInputError


class FileError(OrbitEnvInputError):
    """A file that cannot be read as input, or a path that cannot be written as output (the default
    ``error`` of this module's functions; callers pass their own family's subclass)."""

#: The largest scenario, config or run file read (bytes): every such file here is a few kB.
MAX_INPUT_BYTES = 1 << 20
#: The deepest nesting of lists and mappings read from YAML or JSON (a scenario file needs 3).
MAX_NESTING = 32


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_text_file(path: str | os.PathLike, what: str, error: type[ValueError] = FileError) -> str:
    """The UTF-8 text of the regular file ``path`` (links followed), at most :data:`MAX_INPUT_BYTES`;
    anything else raises ``error`` naming ``what`` (e.g. "the scenario file") and the path."""
    path = Path(path)
    try:
        info = os.stat(path)
    except OSError as exc:
        raise error(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(info.st_mode):
        raise error(f"cannot read {what} {str(path)!r}: it is {_kind(info.st_mode)}; give a regular file")
    if info.st_size > MAX_INPUT_BYTES:
        raise error(f"cannot read {what} {str(path)!r}: {info.st_size} bytes, more than the {MAX_INPUT_BYTES} allowed")
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_INPUT_BYTES + 1)
    except OSError as exc:
        raise error(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from None
    if len(data) > MAX_INPUT_BYTES:  # grew since the stat
        raise error(f"cannot read {what} {str(path)!r}: more than the {MAX_INPUT_BYTES} bytes allowed")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"cannot read {what} {str(path)!r}: not UTF-8 text (byte {exc.start})") from None


def check_nesting(document, what: str, error: type[ValueError] = FileError, limit: int = MAX_NESTING) -> None:
    """Raise ``error`` if ``document`` nests lists and mappings deeper than ``limit``."""
    stack = [(document, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, (dict, list, tuple)):
            if depth > limit:
                raise error(f"{what}: nested more than {limit} levels deep")
            children = node.values() if isinstance(node, dict) else node
            stack.extend((child, depth + 1) for child in children)


def parse_yaml(text: str, what: str, error: type[ValueError] = FileError):
    """``yaml.safe_load(text)`` with aliases refused and nesting bounded (PyYAML needed)."""
    import yaml

    class Loader(yaml.SafeLoader):
        depth = 0

        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                mark = self.peek_event().start_mark
                raise error(f"{what}: YAML aliases (*name) are not allowed (line {mark.line + 1})")
            self.depth += 1
            if self.depth > MAX_NESTING:
                raise error(f"{what}: nested more than {MAX_NESTING} levels deep")
            try:
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

    try:
        return yaml.load(text, Loader=Loader)  # noqa: S506  (a SafeLoader: plain data only)
    except yaml.YAMLError as exc:
        raise error(f"{what} is not valid YAML: {' '.join(str(exc).split())}") from None
    except ValueError as exc:  # PyYAML's int() of a number of more than 4300 digits
        if isinstance(exc, error):
            raise
        raise error(f"{what}: a value YAML cannot read: {exc}") from None


def check_output_file(path: str | os.PathLike, option: str, error: type[ValueError] = FileError) -> Path:
    """The file ``path`` resolves to (a symlink's target), checked writable as a regular file
    before any work: a new file in an existing, writable folder, or an existing regular file."""
    text = os.fspath(path)
    if not str(text).strip():
        raise error(f"{option}: the path is empty")
    if str(text).endswith(("/", os.sep)):
        raise error(f"{option} {text!r}: ends in a separator, so names a folder; give a file path")
    target = Path(os.path.realpath(text))
    try:
        info = os.stat(target)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise error(f"{option} {text!r}: {exc.strerror or exc}") from None
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise error(f"{option} {text!r}: is {_kind(info.st_mode)}; give a regular file path (new or existing)")
    parent = target.parent
    if not parent.is_dir():
        raise error(f"{option} {text!r}: the folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (info is not None and not os.access(target, os.W_OK)):
        raise error(f"{option} {text!r}: not writable")
    return target


def write_text_atomically(path: str | os.PathLike, text: str, option: str, error: type[ValueError] = FileError) -> Path:
    """Write ``text`` to ``path`` as UTF-8 by :func:`write_atomically`; returns the file written."""
    return write_atomically(path, lambda fh: fh.write(text.encode("utf-8")), option, error)


def write_atomically(path: str | os.PathLike, write, option: str, error: type[ValueError] = FileError) -> Path:
    """Write ``path`` (checked by :func:`check_output_file`; a symlink written through) by
    ``write(handle)`` into a temporary binary file beside it, renamed over it; returns the file
    written. The file system's refusal raises ``error``, leaving ``path`` as it was."""
    import tempfile

    target = check_output_file(path, option, error)
    tmp = None
    try:
        # A new temporary name each time (never a planted link), the target's permissions kept.
        handle, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        with os.fdopen(handle, "wb") as fh:
            write(fh)
        if target.exists():
            os.chmod(tmp, stat.S_IMODE(os.stat(target).st_mode))
        else:  # mkstemp's 0600, widened to what a plain open() would give under the umask
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except OSError as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        raise error(f"cannot write {option} {os.fspath(path)!r}: {exc.strerror or exc}") from None
    return target
