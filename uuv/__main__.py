"""`python -m uuv` is the `uuv` command (the launcher starts both processes this way).

Guarded: Dask's worker processes start by multiprocessing's spawn, which imports the parent's main
module again (as `__mp_main__`); unguarded, each worker would run the command once more (and the
CLI's import sits inside `command`, so a worker does not pay for it).
"""

import sys

if sys.argv[1:2] in (["bridge"], ["controller"]):
    # before the heavy imports: a SIGINT/SIGTERM during start-up is recorded and acted on once the
    # process's log is open, so it still ends with a summary and a finalised log; a process that
    # `uuv run` started ends when `uuv run` does, even if it was SIGKILLed
    from uuv.core import signals
    signals.install()
    signals.die_with_parent()
    signals.unblock()



def command() -> int:
    """The `uuv` command (also the console script): a Ctrl-C that lands before the command's own
    handling is in place (while the CLI is imported or its parser built: a second or so on a loaded
    machine) ends it quietly with 130, as one during the run does, instead of a KeyboardInterrupt
    traceback. Once the command runs, `main` says it was interrupted (the flying processes record
    signals and act on them instead)."""
    try:
        from uuv.cli.main import main
        code = main()
    except KeyboardInterrupt:
        print("uuv: interrupted while starting", file=sys.stderr)
        return 130
    if sys.argv[1:2] in (["run"], ["bridge"], ["controller"]):
        # their files are closed: spare the exit's full garbage collection of every module's objects
        # (~50 ms of each flight process's end, measured; the OS frees the memory anyway)
        import gc
        gc.freeze()
    return code


if __name__ == "__main__":
    sys.exit(command())
