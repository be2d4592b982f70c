"""Fixtures of the firmware tests: the C library built by cbuild (plain and with UBSan)."""

import pytest

from firmware import cbuild


@pytest.fixture(scope="session", params=[False, True], ids=["gcc", "gcc-ubsan"])
def clib(request):
    """The firmware C library, built with and without -fsanitize=undefined."""
    return cbuild.load(sanitize=request.param)


@pytest.fixture(scope="session")
def clib_plain():
    """The firmware C library without sanitizer."""
    return cbuild.load(sanitize=False)
