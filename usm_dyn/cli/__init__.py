"""The ``usm`` command line.

``usm simulate passive --t-final 10 --save run.npz --plot out``
``usm simulate thesis-motion --controller aidc --save run.npz --plot out``
``usm simulate thesis-valve --controller fc --stuck --sensor-noise 0.1 --save run.npz --plot out``
``usm report thesis-motion --out docs/thesis-motion``
``usm simulate thesis-motion --view`` (watch it live in the browser)
``usm view run.npz --html replay.html --screenshot end.png``
``usm scenarios``, ``usm urdf [--check]``, ``usm codegen --variant thesis --out DIR``
``usm sweep thesis-motion --controller aidc --samples 200 --vary theta=scale:uniform:0.5:2 --out DIR``

Errors print as one line (``error: ...``) and exit with status 2; ``--debug``
shows the traceback instead.

Layer: the top; it may import every other layer, and nothing imports it.
"""

from __future__ import annotations

import sys
import threading

from usm_dyn.errors import UsmError

__all__ = ["main"]


def _terminate(signum, frame):
    """SIGTERM as Ctrl-C: the atomic writes then remove their temporary files."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    import signal

    from usm_dyn.cli.parser import build_parser, join_negative_numbers

    parser = build_parser()
    args = parser.parse_args(join_negative_numbers(sys.argv[1:] if argv is None else list(argv)))
    previous = (
        signal.signal(signal.SIGTERM, _terminate) if threading.current_thread() is threading.main_thread() else None
    )
    try:
        return args.func(args)
    except UsmError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
