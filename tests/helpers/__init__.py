"""What the tests share: rigs, spies, configuration builders, log makers and readers. No
fixtures (those live in the conftest.py files) and no tests."""
