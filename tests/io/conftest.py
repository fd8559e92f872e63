"""The page tests' browser: one headless Chromium for the whole session (browser_testlib), or a
skip saying what to install."""

import pytest

import browser_testlib


@pytest.fixture(scope="session")
def browser():
  driver = browser_testlib.start_browser()
  yield driver
  driver.quit()
