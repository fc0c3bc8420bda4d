"""The test tiers hold: a test taking the `sim` fixture lands in the stack tier by itself, and an unmarked test that
starts the real processes fails in the fast tier, naming the marker it needs."""

from pathlib import Path

pytest_plugins = ["pytester"]

CONFTEST = (Path(__file__).parent / "conftest.py").read_text()
TESTS = '''
import pytest
from tools.simulation import Simulation


def test_takes_the_fixture(sim):
    pass


def test_starts_the_processes_unmarked():
    with Simulation():
        pass


@pytest.mark.stack
def test_marked():
    pass


def test_fast():
    pass
'''


def test_sim_fixture_users_are_stack_tests(pytester):
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_tiers_inner=TESTS)
    fast = pytester.runpytest("--collect-only", "-q", "-m", "not stack")
    assert sorted(line.split("::")[1] for line in fast.outlines if "::" in line) == [
        "test_fast", "test_starts_the_processes_unmarked"]
    stack = pytester.runpytest("--collect-only", "-q", "-m", "stack")
    assert sorted(line.split("::")[1] for line in stack.outlines if "::" in line) == [
        "test_marked", "test_takes_the_fixture"]


def test_an_unmarked_test_that_starts_the_processes_fails(pytester):
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_tiers_inner=TESTS)
    result = pytester.runpytest("-q", "-m", "not stack", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1, deselected=2)
    result.stdout.fnmatch_lines(["*test_starts_the_processes_unmarked starts the plant and autopilot: mark it "
                                 "@pytest.mark.stack*"])
