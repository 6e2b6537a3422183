"""``python -m flexrail``: the same as the ``flexrail`` command."""

import signal
import sys


def _stopped_early(signum, frame):
    # a signal before the command line has installed its own handlers (the imports):
    # the same one line and status as later (cli.main)
    stop = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}
    code, word = stop.get(signum, (130, "interrupted"))
    for s in stop:
        signal.signal(s, signal.SIG_IGN)
    print(f"flexrail: {word}", file=sys.stderr, flush=True)
    raise SystemExit(code)


# a signal that the parent ignores stays ignored (``nohup``, a job a script sent to the
# background, as the interpreter itself and every shell tool do)
for _sig in (signal.SIGINT, signal.SIGTERM):
    if signal.getsignal(_sig) is not signal.SIG_IGN:
        signal.signal(_sig, _stopped_early)

from flexrail.cli import main  # noqa: E402

sys.exit(main())
