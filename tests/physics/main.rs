//! Physics tests of the engine against analytic and conserved quantities (issue 2), run on
//! every available backend. Tolerances are the bar; each test's doc comment derives its
//! expected value.

mod collisions;
mod columns;
mod determinism;
mod ensemble;
mod failures;
mod observation;
mod parity;
