//! The runner: suites to scenarios to sequences to every method, results to tables.
