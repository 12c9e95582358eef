"""Every exit code of the ``calib`` commands, defined once (README, "Exit codes").

A command's ``--help`` lists the ones it uses. 2 is always bad input or usage; 3
means "some skipped" for the commands that read several logs and "locked" for the
scheduled job (another job holds the file: not an alert).
"""

EXIT_OK = 0
#: an update or a file failed validation (the data gate or the closed loop)
EXIT_VALIDATION_FAILED = 1
#: bad input, usage or configuration: one line on stderr
EXIT_BAD_INPUT = 2
EXIT_BAD_CONFIG = EXIT_BAD_INPUT
#: ``inspect`` / ``estimate``: some of several logs were skipped
EXIT_SOME_SKIPPED = 3
#: the scheduled job: another job holds the parameter file's lock
EXIT_LOCKED = 3
#: ``fleet``: a joint needs attention
EXIT_ATTENTION = 4
#: ``fleet``: a joint's job raised, or its worker was lost every time
EXIT_CRASHED = 5
