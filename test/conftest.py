"""Shared fixtures of the cross-package tests."""
import os
import subprocess
import sys

import pytest


def run_cli(*args, timeout=120, env=None):
    """Run the installed ``twolink`` command; return the CompletedProcess."""
    return subprocess.run(['twolink', *args], capture_output=True, text=True, timeout=timeout,
                          env=env or os.environ.copy())


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture(scope='session')
def python():
    return sys.executable
