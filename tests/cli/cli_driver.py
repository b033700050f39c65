"""Run many ``qdot`` command lines in one process (so the test suite pays jax's import once).

    python tests/cli/cli_driver.py CASES.json RESULTS.json

CASES.json maps a case name to {"argv": [...], "block": [module, ...]}. Every case runs the
installed ``qdot`` console script (the file next to the interpreter) with ``runpy``, as its own
``__main__``, with stdout and stderr captured; ``block`` makes those modules unimportable for the
case. An exception that escapes the command is recorded as its traceback, exit status 1, exactly
as the interpreter would print it.
"""

import contextlib
import io
import json
import runpy
import sys
import traceback
from pathlib import Path

SCRIPT = str(Path(sys.executable).with_name("qdot"))


def run_case(argv, block=()):
    out, err = io.StringIO(), io.StringIO()
    saved = {m: sys.modules.get(m) for m in block}
    for m in block:
        sys.modules[m] = None  # `import m` now raises ImportError
    sys.argv = [SCRIPT, *argv]
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            runpy.run_path(SCRIPT, run_name="__main__")
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:  # what the interpreter would print for an uncaught exception
            err.write(traceback.format_exc())
            code = 1
    for m, mod in saved.items():
        if mod is None:
            sys.modules.pop(m, None)
        else:
            sys.modules[m] = mod
    return {"code": code, "stdout": out.getvalue(), "stderr": err.getvalue()}


def main():
    cases_file, results_file = Path(sys.argv[1]), Path(sys.argv[2])
    cases = json.loads(cases_file.read_text())
    results = {name: run_case(c["argv"], c.get("block", ())) for name, c in cases.items()}
    results_file.write_text(json.dumps(results))


if __name__ == "__main__":
    main()
