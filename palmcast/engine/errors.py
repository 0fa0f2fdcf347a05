"""The engine's exceptions: one root, and an exit code per kind.

Every message is one line that names the file (and line, key) at fault and
says what is valid.
"""

from __future__ import annotations


class EngineError(Exception):
    """Root of every error the engine raises on purpose."""

    exit_code = 1


class SpecError(EngineError):
    """pipeline.yaml (or a profile, an override, a stage name) is invalid."""

    exit_code = 2


class UsageError(EngineError):
    """Bad command-line arguments."""

    exit_code = 2


class CodeAnalysisError(EngineError):
    """A stage's code cannot be analysed (syntax error, dynamic import, missing module)."""

    exit_code = 2


class StageError(EngineError):
    """A stage failed or broke its contract (missing or undeclared output)."""

    exit_code = 1


class StoreError(EngineError):
    """The artifact store holds something unexpected (corrupt or missing artifact)."""

    exit_code = 1


class ExecutorError(EngineError):
    """The executor cannot run the plan (Ray missing or unreachable, a stage no node can place)."""

    exit_code = 2


class RemoteError(EngineError):
    """A remote cannot be reached, refuses the credentials, or holds something unexpected."""

    exit_code = 1
