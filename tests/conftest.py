"""Shared pytest configuration."""

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _private_state_dir(tmp_path_factory, monkeypatch):
    """Every test (and every sbw-ecu it starts) keeps its fault memory under a temporary
    $XDG_STATE_HOME, never in the user's ~/.local/state."""
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path_factory.mktemp("state")))
