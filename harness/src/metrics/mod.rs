//! The metrics of DESIGN section 6, each with a name, a version and a declared aggregation.
