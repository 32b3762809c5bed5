"""What every test of the package shares: the laneplay binary the tests compare with, and the
plugins both use (those beside that binary, so the plugin checksums in the logs agree)."""

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = pathlib.Path(os.environ.get("LANEPLAY_BIN", ROOT / "target" / "debug" / "laneplay"))

# Before laneplay is imported: its own search comes after LANEPLAY_PLUGIN_DIR.
os.environ["LANEPLAY_PLUGIN_DIR"] = str(BIN.parent)


@pytest.fixture(scope="session")
def laneplay_bin():
    if not BIN.is_file():
        pytest.fail(f"{BIN} is missing: build the workspace first (cargo build --workspace)")
    return BIN


@pytest.fixture(scope="session")
def root():
    return ROOT
