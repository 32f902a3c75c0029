"""What C/C++ libraries print while decoding a file (libpng's ``libpng error: ...``, OpenEXR's
``EXR_ERR_...`` lines and ``Warning: ...``), caught instead of reaching the terminal.

A corrupt PNG or EXR makes those libraries write to file descriptors 1 and 2 directly, beside
the exception (or the ``None``) they return. :func:`captured_native_output` points both
descriptors at a temporary file for the length of one decode, so that the reader can put the
library's words into its one-line error; after a successful decode the text is passed on to
stderr unchanged, so nothing is hidden.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
import threading
from collections.abc import Iterator

_LOCK = threading.Lock()


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # pragma: no cover - no C library to flush
        pass


class NativeOutput:
    """The text caught by :func:`captured_native_output` (``text`` is set on exit)."""

    text: str = ""

    def first_line(self, limit: int = 200) -> str:
        """The first non-empty line, trimmed to ``limit`` characters ('' when none)."""
        for line in self.text.splitlines():
            if line.strip():
                return " ".join(line.split())[:limit]
        return ""


@contextlib.contextmanager
def captured_native_output(pass_on: bool = True) -> Iterator[NativeOutput]:
    """Catch what native code writes to fds 1 and 2 inside the block.

    On a normal exit the caught text is written to fd 2 when ``pass_on``; when the block raises,
    it is only kept in the yielded :class:`NativeOutput` (the caller's error carries it).
    """
    out = NativeOutput()
    with _LOCK:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (AttributeError, ValueError, OSError):
                pass
        try:
            sink = tempfile.TemporaryFile()
            saved = [os.dup(1), os.dup(2)]
        except OSError:  # no spare descriptors: decode without catching
            yield out
            return
        ok = False
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            try:
                yield out
                ok = True
            finally:
                _flush_c_stdio()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                sink.seek(0)
                out.text = sink.read().decode("utf-8", "replace")
        finally:
            for fd in saved:
                os.close(fd)
            sink.close()
        if ok and pass_on and out.text:
            try:
                os.write(2, out.text.encode("utf-8", "replace"))
            except OSError:  # pragma: no cover
                pass
