"""Fixtures of the network tests."""

import pytest
from _nettools import small_network

from pneugym.network import save_network


@pytest.fixture
def net_file(tmp_path):
    """:func:`_nettools.small_network` saved as TOML."""
    return save_network(small_network(), tmp_path / "net.toml")
