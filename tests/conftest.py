"""Every test runs with its own data home: the default store, the installed model versions
and retraining work folders go to a temporary folder, never to the user's
``~/.local/share/railtwin`` (``XDG_DATA_HOME``, ``RAILTWIN_MODELS_DIR``,
``RAILTWIN_RETRAIN_DIR``; a test that sets one itself overrides it)."""

import pytest


@pytest.fixture(autouse=True)
def _private_data_home(tmp_path_factory, monkeypatch):
    home = tmp_path_factory.mktemp("data_home")
    monkeypatch.setenv("XDG_DATA_HOME", str(home))
    monkeypatch.setenv("RAILTWIN_MODELS_DIR", str(home / "railtwin" / "models"))
    monkeypatch.setenv("RAILTWIN_RETRAIN_DIR", str(home / "railtwin" / "retrain"))
    monkeypatch.delenv("RAILTWIN_DB", raising=False)
