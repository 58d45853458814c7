"""The conformance suite: vector cases and property tests, run by the plugin.

Run it with ``python -m agvloc.conformance`` (which prints the report) or
``pytest --pyargs agvloc.conformance.suite [--impl module:object | --impl-cmd CMD]``.
"""
