//! The server's dependency tree has no HTTP client and no TLS: `cargo tree` of this
//! crate's normal dependencies (what the `mpc-function` binary and its containers build)
//! names neither `mpc-client` nor reqwest, rustls, ring or any other TLS crate. The
//! benchmark client that needs them is the crate `mpc-bench`; `mpc-client` is only a
//! dev-dependency here, for `e2e.rs`.

use std::process::Command;

/// Crates that an HTTP client or TLS brings in.
const FORBIDDEN: [&str; 9] = [
    "mpc-client",
    "reqwest",
    "hyper-rustls",
    "rustls",
    "rustls-pki-types",
    "ring",
    "aws-lc-rs",
    "openssl",
    "native-tls",
];

#[test]
fn the_servers_normal_dependencies_have_no_http_client_or_tls() {
    let output = Command::new(env!("CARGO"))
        .args([
            "tree",
            "--offline",
            "--locked",
            "-p",
            "mpc-function",
            "-e",
            "normal",
            "--prefix",
            "none",
            "--format",
            "{p}",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo tree runs");
    let tree = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    // One package a line: "name vX.Y.Z (...)", "(*)" after one already listed.
    let names: Vec<&str> = tree
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .collect();
    // Not vacuous: the tree is the server's, with its HTTP server and solver.
    for present in ["mpc-function", "axum", "tokio", "clarabel"] {
        assert!(names.contains(&present), "{present} not in:\n{tree}");
    }
    let found: Vec<&str> = FORBIDDEN
        .iter()
        .copied()
        .filter(|name| names.contains(name))
        .collect();
    assert!(
        found.is_empty(),
        "the server's normal dependencies include {found:?}:\n{tree}"
    );
    // Any crate named for TLS, not only those listed.
    let tls: Vec<&&str> = names
        .iter()
        .filter(|name| name.contains("tls") || name.contains("ssl"))
        .collect();
    assert!(tls.is_empty(), "TLS crates in the server's tree: {tls:?}");
}
