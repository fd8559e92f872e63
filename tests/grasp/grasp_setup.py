"""Budgets shared by the grasp tests and their fixtures (a module of its own, not conftest:
tests/conftest.py is imported as "conftest" too, so ``from conftest import ...`` is ambiguous)."""

#: The search budgets the tests use (the functions' defaults).
SEARCH = dict()
PSO = dict()
