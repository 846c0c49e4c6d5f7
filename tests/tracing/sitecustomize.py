"""Imported at the start of every Python process whose PYTHONPATH holds this folder: with
KTRL_TRACE set, it records which files under src/ktrl have a function called while the process
runs, leaving out calls made while a module is being imported, and writes them with the
process's argv to KTRL_TRACE/<pid>.json at exit (tests/test_pipeline*.py read them).

sys.settrace sees each Python call once, without C calls; a frame is traced line by line only
while it is a module body being imported, so that its return closes the import. A module that a
stage uses only for its constants, with no function of it called, is not recorded."""

import atexit
import json
import os
import sys
import threading

_DIR = os.environ.get("KTRL_TRACE")
if _DIR:
    _SRC = os.path.join(os.path.abspath(os.environ.get("KTRL_TRACE_SRC", "src")), "ktrl") + os.sep
    _seen: set = set()
    _files: set = set()
    _depth = threading.local()  # module bodies being imported, per thread

    def _module_body(frame, event, arg):
        if event == "return":
            _depth.n -= 1
        return _module_body

    def _call(frame, event, arg):
        code = frame.f_code
        if code.co_name == "<module>":
            if frame.f_globals.get("__name__") == "__main__":
                return None
            _depth.n = getattr(_depth, "n", 0) + 1
            return _module_body
        if getattr(_depth, "n", 0) == 0 and code not in _seen:
            _seen.add(code)
            if code.co_filename.startswith(_SRC):
                _files.add(code.co_filename)
        return None

    def _write():
        sys.settrace(None)
        rel = sorted("src/ktrl/" + f[len(_SRC):].replace(os.sep, "/") for f in _files)
        with open(os.path.join(_DIR, f"{os.getpid()}.json"), "w") as out:
            json.dump({"argv": sys.argv, "files": rel}, out)

    atexit.register(_write)
    sys.settrace(_call)
    threading.settrace(_call)
