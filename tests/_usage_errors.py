"""One check for the studies' command lines: a refused option is a usage error
(exit code 2) raised before any work."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import pytest


def refused(
    module: ModuleType,
    work: str,
    argv: list[str],
    search: Path | None,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> str:
    """``module.main(argv)``, with the token ``SEARCH`` in ``argv`` standing for the
    file ``search`` (if any) and ``module.<work>`` failing the test if it is
    called; checks the exit code and returns the error text."""

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"{work} ran")

    monkeypatch.setattr(module, work, never)
    with pytest.raises(SystemExit) as excinfo:
        module.main([str(search) if a == "SEARCH" and search else a for a in argv])
    assert excinfo.value.code == 2
    return capsys.readouterr().err
