//! `fmu-package`: writes the FMU for one problem spec, by default
//! `target/fmu/AssistedController.fmu` for `ball-and-beam`.
//!
//! ```text
//! cargo run --release -p controller-fmu --bin fmu-package
//! cargo run --release -p controller-fmu --bin fmu-package -- --problem my-plant.toml --out MyPlant.fmu --model-identifier MyPlant
//! cargo run --release -p controller-fmu --bin fmu-package -- --problem my-plant.toml --variables-md
//! cargo run --release -p controller-fmu --bin fmu-package -- --plant --problem ball-and-beam-nonlinear --out BallBeam.fmu
//! ```
//!
//! `--plant` writes the spec's true plant as an FMU instead (model identifier `Plant`
//! by default): inputs `u[1..m]`, outputs `y[1..p]` and `x[1..n]`, parameters
//! `x0[1..n]`, one sample per step (see `controller_fmu::fmi::plant`). It is the same
//! library; `resources/plant.json` makes its instances plants.
//!
//! `--variables-md` prints the FMU's variables and parameters as a Markdown table
//! instead of packaging (for the default FMU it is `controller-fmu/docs/variables.md`).
//!
//! The FMU binary is the crate's cdylib, `libcontroller_fmu.so`, next to this program
//! (`target/release`). `cargo run` builds only the rlib for a bin, so when started by
//! cargo (the `CARGO` variable is set) this program first runs
//! `cargo build -p controller-fmu --lib` with its own profile and target directory,
//! which is a no-op when the library is current: the command above always packages
//! the current code. That build runs without the variables `cargo run` sets to describe
//! this package (`CARGO_MANIFEST_DIR`, `CARGO_PKG_*`, ...), so it shares every artifact
//! with a `cargo build` started from the shell and rebuilds nothing that is current. `--lib FILE` packages another build instead. The library is the
//! same for every spec and model identifier (it exports the plain `fmi2*` names); only
//! the description, the spec in `resources/` and the library's file name differ.
//!
//! Every failure is one line on stderr: exit code 2 for bad input (arguments, a model
//! identifier, a spec that cannot be read or designed), 1 when packaging failed (the
//! library's build, a file that cannot be written).

use std::ffi::OsString;
use std::fs;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use anyhow::{Context, Result, bail};
use clap::Parser;
use controller_fmu::fmi::package::{self, binary_path};
use controller_fmu::fmi::plant::{PLANT_MODEL_IDENTIFIER, PlantFmuSpec};
use controller_fmu::fmi::{FmuSpec, MODEL_IDENTIFIER};

/// Packages the FMI 2.0 Co-Simulation FMU of the assisted controller.
#[derive(Debug, Parser)]
#[command(name = "fmu-package", version)]
struct Args {
    /// The FMU binary [default: libcontroller_fmu.so next to this program].
    #[arg(long, value_name = "FILE")]
    lib: Option<PathBuf>,
    /// The problem the FMU is made for: a catalog name or a JSON/TOML spec file.
    #[arg(long, value_name = "NAME|FILE", default_value = "ball-and-beam")]
    problem: String,
    /// Where to write the FMU [default: TARGET_DIR/fmu/<MODEL_IDENTIFIER>.fmu].
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// The model identifier: the FMU's modelName and the name of its shared library
    /// [default: AssistedController, with --plant: Plant].
    #[arg(long, value_name = "ID")]
    model_identifier: Option<String>,
    /// Package the spec's true plant (its `plant` section, else its model) as an FMU
    /// instead of the controller.
    #[arg(long)]
    plant: bool,
    /// Do not run cargo to build the library first.
    #[arg(long)]
    no_build: bool,
    /// Print the FMU's variables and parameters as Markdown (the table its
    /// modelDescription.xml is written from) and exit, without packaging.
    #[arg(long)]
    variables_md: bool,
}

/// Builds the cdylib with the profile and target directory of this program.
fn build_library(exe_dir: &Path) -> Result<()> {
    let Some(cargo) = std::env::var_os("CARGO") else {
        // Not started by cargo: package what is there.
        return Ok(());
    };
    let profile = exe_dir
        .file_name()
        .and_then(|n| n.to_str())
        .context("the profile directory of this program has no name")?;
    let target_dir = exe_dir
        .parent()
        .context("this program is not inside a cargo target directory")?;
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    let mut cmd = Command::new(cargo);
    for name in cargo_run_variables(std::env::vars_os().map(|(name, _)| name)) {
        cmd.env_remove(name);
    }
    cmd.arg("build")
        .arg("--manifest-path")
        .arg(&manifest)
        .args(["-p", "controller-fmu", "--lib"])
        .env("CARGO_TARGET_DIR", target_dir);
    match profile {
        "debug" => {}
        "release" => {
            cmd.arg("--release");
        }
        other => {
            cmd.args(["--profile", other]);
        }
    }
    let status = cmd
        .status()
        .context("cannot run cargo to build the FMU library")?;
    if !status.success() {
        bail!("`cargo build -p controller-fmu --lib` failed ({status})");
    }
    Ok(())
}

/// The variables `cargo run` sets for the program it runs that describe this package
/// (`CARGO_MANIFEST_DIR`, `CARGO_MANIFEST_PATH`, `CARGO_PKG_*`, `CARGO_CRATE_NAME`,
/// `CARGO_BIN_NAME`, `CARGO_PRIMARY_PACKAGE`), of the given names. The inner `cargo
/// build` must not inherit them: a build script that declares
/// `rerun-if-env-changed` on one of them (ring's does, for `CARGO_MANIFEST_DIR` and
/// `CARGO_PKG_*`) is compared against cargo's own environment, which a shell-started
/// cargo lacks. Inherited, they would rerun ring's build script and rebuild the TLS
/// stack and this crate on every call, and the next `cargo build` or `cargo run` from
/// the shell would rebuild them back.
fn cargo_run_variables(names: impl Iterator<Item = OsString>) -> Vec<OsString> {
    const EXACT: [&str; 5] = [
        "CARGO_MANIFEST_DIR",
        "CARGO_MANIFEST_PATH",
        "CARGO_CRATE_NAME",
        "CARGO_BIN_NAME",
        "CARGO_PRIMARY_PACKAGE",
    ];
    names
        .filter(|name| {
            name.to_str()
                .is_some_and(|name| EXACT.contains(&name) || name.starts_with("CARGO_PKG_"))
        })
        .collect()
}

/// What is packaged: the controller or the plant of a spec.
enum Made {
    Controller(FmuSpec),
    Plant(PlantFmuSpec),
}

/// Bad input: exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Usage(String);

fn usage(e: impl std::fmt::Display) -> anyhow::Error {
    Usage(e.to_string()).into()
}

fn main() -> ExitCode {
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(e) => {
            // --help and --version print and succeed; a bad argument is exit 2.
            let code = e.exit_code();
            let _ = e.print();
            return ExitCode::from(u8::try_from(code).unwrap_or(2));
        }
    };
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the causes joined, newlines of a cause flattened.
            let line = e
                .chain()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(": ")
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ");
            let _ = writeln!(std::io::stderr(), "error: {line}");
            if e.downcast_ref::<Usage>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Stdout's reader has gone (`fmu-package --variables-md | head -1`): nothing more to
/// say, and no failure.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.downcast_ref::<std::io::Error>()
        .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
}

fn run(args: Args) -> Result<()> {
    let model_identifier = args.model_identifier.clone().unwrap_or_else(|| {
        if args.plant {
            PLANT_MODEL_IDENTIFIER
        } else {
            MODEL_IDENTIFIER
        }
        .to_owned()
    });
    package::check_model_identifier(&model_identifier).map_err(usage)?;
    let spec = plant_model::catalog::resolve(&args.problem)
        .map_err(|e| usage(format!("--problem: {e}")))?;
    let made = if args.plant {
        if args.variables_md {
            return Err(usage(
                "--variables-md describes the controller FMU; the plant FMU's variables are in its documentation/index.html",
            ));
        }
        Made::Plant(PlantFmuSpec::new(&spec))
    } else {
        // The design must exist (stabilizable, a terminal set), or the FMU would only
        // fail at initialization.
        plant_model::Design::new(spec.clone())
            .map_err(|e| usage(format!("--problem {}: {e}", args.problem)))?;
        Made::Controller(FmuSpec::new(&spec))
    };
    if let (true, Made::Controller(fmu)) = (args.variables_md, &made) {
        let mut stdout = std::io::stdout().lock();
        stdout.write_all(package::variables_markdown(fmu, &model_identifier).as_bytes())?;
        stdout.flush()?;
        return Ok(());
    }
    let exe = std::env::current_exe().context("cannot locate this program")?;
    let exe_dir = exe
        .parent()
        .context("this program has no parent directory")?
        .to_path_buf();
    let lib = match args.lib {
        Some(lib) => lib,
        None => {
            if !args.no_build {
                build_library(&exe_dir)?;
            }
            exe_dir.join("libcontroller_fmu.so")
        }
    };
    if !lib.is_file() {
        return Err(usage(format!(
            "the FMU binary {} does not exist; build it with `cargo build --release -p controller-fmu` \
             (or pass --lib FILE)",
            lib.display()
        )));
    }
    warn_if_stale(&lib);
    let out = match args.out {
        Some(out) => out,
        // <target>/release/fmu-package -> <target>/fmu/AssistedController.fmu
        None => exe_dir
            .parent()
            .context("this program is not inside a cargo target directory")?
            .join("fmu")
            .join(format!("{model_identifier}.fmu")),
    };
    let binary = fs::read(&lib).with_context(|| format!("cannot read {}", lib.display()))?;
    if let Some(dir) = out.parent() {
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    // Write next to the target and rename, so a failure never leaves a broken FMU.
    let partial = out.with_extension("fmu.partial");
    let file = fs::File::create(&partial)
        .with_context(|| format!("cannot create {}", partial.display()))?;
    let writer = BufWriter::new(file);
    match &made {
        Made::Controller(fmu) => {
            package::write_fmu(&binary, fmu, &model_identifier, writer).map(drop)
        }
        Made::Plant(fmu) => {
            package::write_plant_fmu(&binary, fmu, &model_identifier, writer).map(drop)
        }
    }
    .with_context(|| format!("cannot package {}", lib.display()))?;
    fs::rename(&partial, &out).with_context(|| format!("cannot write {}", out.display()))?;
    let size = fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
    let (what, guid) = match &made {
        Made::Controller(fmu) => (
            format!("problem {:?} ({})", spec.name, fmu.table().dims()),
            fmu.guid(),
        ),
        Made::Plant(fmu) => (
            format!(
                "the true plant of {:?} ({})",
                spec.name,
                controller_fmu::fmi::plant::plant_dims(&spec)
            ),
            fmu.guid(),
        ),
    };
    writeln!(
        std::io::stdout(),
        "wrote {} ({:.1} MB) for {what}, GUID {guid}, {} from {}",
        out.display(),
        size as f64 / 1e6,
        binary_path(&model_identifier),
        lib.display()
    )?;
    Ok(())
}

/// A shared library older than the crate's rlib beside it is stale: the crate was
/// rebuilt since (for this program, say) without its `cdylib`. One build writes both
/// together, so unlike this program's own time (linked later, minutes later on a busy
/// machine) the rlib's tells a stale library from a fresh one.
fn warn_if_stale(lib: &Path) {
    let modified = |p: &Path| fs::metadata(p).and_then(|m| m.modified()).ok();
    let rlib = lib.with_file_name("libcontroller_fmu.rlib");
    if let (Some(lib_time), Some(rlib_time)) = (modified(lib), modified(&rlib)) {
        if lib_time + std::time::Duration::from_secs(60) < rlib_time {
            eprintln!(
                "warning: {} is older than {}; rebuild it with `cargo build --release -p controller-fmu`",
                lib.display(),
                rlib.display()
            );
        }
    }
}
