"""RAF's validation suite: each case runs RAF through its public builders against an analytic
solution, a conservation law or a published experiment, and reports its error beside a stated
tolerance (docs/validation.md). ``raf-validate`` runs the cases and writes results/validation/;
the tests run a small version of each."""
