//! Cross-crate tests of the workspace; the tests themselves are in `tests/tests/`.
//!
//! Each crate tests itself; what lives here is what only shows when the parts are put
//! together the way a user puts them together: a problem spec the user wrote (not a
//! catalog entry), loaded by the MPC function from a file and by the controller from
//! the same file, talking real HTTP on loopback, closing the loop on the simulated
//! plant of `plant-model`.
