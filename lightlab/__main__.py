"""``python -m lightlab`` and the ``lightlab`` command. The CLI is imported here, inside the
interrupt handling, so that a Ctrl-C while its modules load (about a second) is one line and
exit 130 too, not an import traceback."""

import sys

INTERRUPT_EXIT_CODE = 130  # as lightlab.io.interrupt's (not imported: this must stay instant)


def run() -> int:
    """Entry point: the CLI's exit code (130 for a Ctrl-C at any point)."""
    try:
        from lightlab.cli import main  # inside the try: a Ctrl-C while the CLI loads is one line
    except KeyboardInterrupt:
        print("lightlab: interrupted while starting; nothing was written", file=sys.stderr, flush=True)
        return INTERRUPT_EXIT_CODE
    return main()


if __name__ == "__main__":
    sys.exit(run())
