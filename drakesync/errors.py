"""The one exception family of drakesync.

Every error a user can cause or meet derives from `DrakesyncError` and
carries a one-line message; `drakesync.cli.main` maps the classes to exit
statuses in one place (`EXIT_STATUS` there).  Library code raises these and
never prints.

- `ScenarioError`: a user mistake in a scenario (file, key path, what is wrong).
- `UsageError`: a bad command-line value or option combination.
- `RunRefused`: a valid scenario that this run will not do (an engine whose
  assumptions do not hold, a size past the memory limit, a missing tool).
- `ExportError`: an FMU could not be built (a missing package or tool).
- `SignalNotLogged`: a Result signal that the run did not log.
"""

from __future__ import annotations


class DrakesyncError(Exception):
    """Base of every drakesync error; the message is one line."""


class ScenarioError(DrakesyncError, ValueError):
    """A user mistake in a scenario: the message names the file, the key path
    and what is wrong."""


class UsageError(DrakesyncError):
    """A bad command-line value or combination of options."""


class RunRefused(ScenarioError):
    """A valid scenario that the chosen engine or limit refuses; the message
    says why and what to use instead."""


class ExportError(DrakesyncError):
    """An FMU export that failed for a reason outside the scenario (a missing
    package or tool, a failed build)."""


class SignalNotLogged(DrakesyncError, LookupError):
    """A Result's signal that its run did not log (`Result.logged` says
    which it did)."""
