//! What several of this crate's integration tests share.

use std::sync::OnceLock;

use mpc_function::{Engine, EngineConfig};

/// The engine as the binary configures it (longer horizons may be derived from shorter
/// ones), built once per test binary.
pub fn engine() -> Engine {
    static ENGINE: OnceLock<Engine> = OnceLock::new();
    ENGINE
        .get_or_init(|| {
            Engine::with_catalog(EngineConfig {
                derive_from_shorter: true,
                ..EngineConfig::default()
            })
            .unwrap()
        })
        .clone()
}
