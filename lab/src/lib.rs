//! The lab: probes (`examples/`) and experiment runs (`runs/`) that the docs cite as evidence for the
//! product's design choices. Nothing in the product imports it; see README.md.
