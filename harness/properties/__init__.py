"""The hypothesis intersection properties, shared by the tests and the report.

    python -m harness.properties --out properties.json          # the quick budget
    python -m harness.properties --preset full --seed 7

    cases     the generated cases (rays, triangles, spheres, soups) and recorded failures
    exact     the exact rational references, the properties' oracle
    checks    one check per property: a kernel and a case in, AssertionError out
    registry  PROPERTIES: what each asserts, its oracle, its strategy, open findings
    runner    hypothesis_test (the tests' and the runner's one way to run a property) and
              run_properties (examples, seed, outcome, minimal counterexample)
"""
