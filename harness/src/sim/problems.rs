//! The problems known to the in-process function: catalog names, and spec files
//! loaded into its engine on first use.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use mpc_function::Engine;
use plant_model::{Design, catalog};

/// The problems known to the in-process function, loading spec files on first use.
#[derive(Debug)]
pub struct Problems {
    engine: Engine,
    loaded: Mutex<HashMap<PathBuf, String>>,
}

impl Problems {
    /// Wraps an engine (normally [`Engine::with_catalog`]).
    pub fn new(engine: Engine) -> Problems {
        Problems {
            engine,
            loaded: Mutex::new(HashMap::new()),
        }
    }

    /// The engine.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The function's name for a problem reference (catalog name or file) and its design.
    pub fn design(&self, problem: &str) -> Result<(String, Arc<Design>), String> {
        if let Some(d) = self.engine.design(problem) {
            return Ok((problem.to_string(), d));
        }
        let path = PathBuf::from(problem);
        if !path.is_file() {
            return Err(catalog::resolve(problem)
                .err()
                .map_or_else(|| "not loaded".to_string(), |e| e.to_string()));
        }
        let canonical = path.canonicalize().unwrap_or(path.clone());
        // One loader at a time: the engine refuses a name loaded twice.
        let mut loaded = self
            .loaded
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let name = match loaded.get(&canonical) {
            Some(name) => name.clone(),
            None => {
                let names = self
                    .engine
                    .load_problems(&canonical)
                    .map_err(|e| e.to_string())?;
                let name = names
                    .into_iter()
                    .next()
                    .ok_or_else(|| "the file holds no spec".to_string())?;
                loaded.insert(canonical, name.clone());
                name
            }
        };
        let design = self
            .engine
            .design(&name)
            .ok_or_else(|| format!("{name} was loaded but is not known to the engine"))?;
        Ok((name, design))
    }
}
