//! The scenario format and the output files documented in `harness/README.md` are the
//! harness's: every scenario example loads with the scenario loader and runs, the key
//! tables list exactly the keys of the scenario types, and the documented CSV headers
//! are the ones written.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use harness::latency::{LatencyModel, Lognormal, TraceOrder};
use harness::node::{ColdStart, ExecModel, NodeConfig, Window};
use harness::results::RunResult;
use harness::scenario::{
    PlantSection, ReferenceSection, Scenario, ScenarioFile, Step, TimingSection,
};
use harness::sim::{self, Problems, RunOptions};
use harness::wrong::WrongAnswers;

const README: &str = include_str!("../README.md");

/// The text of the README section under the heading line `heading`, up to the next
/// heading of the same or a higher level (headings inside code blocks do not count).
fn section(heading: &str) -> String {
    let level = heading.chars().take_while(|&c| c == '#').count();
    let mut lines = README.lines().skip_while(|l| *l != heading);
    assert!(
        lines.next().is_some(),
        "harness/README.md has no heading {heading:?}"
    );
    let mut out = String::new();
    let mut in_code = false;
    for line in lines {
        if line.trim_start().starts_with("```") {
            in_code = !in_code;
        }
        let hashes = line.chars().take_while(|&c| c == '#').count();
        if !in_code && hashes > 0 && hashes <= level && line[hashes..].starts_with(' ') {
            break;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// The code spans that open the rows of the tables in `text` (`| \`key\` | ...`).
fn table_keys(text: &str) -> BTreeSet<String> {
    text.lines()
        .filter_map(|line| line.strip_prefix("| `"))
        .filter_map(|rest| rest.split_once('`'))
        .map(|(key, _)| key.to_owned())
        .collect()
}

/// The first table of a section's `text`, its lines joined.
fn first_table(text: &str) -> String {
    text.lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .collect::<Vec<_>>()
        .join("\n")
}

fn keys<T: serde::Serialize>(value: &T) -> BTreeSet<String> {
    match serde_json::to_value(value).unwrap() {
        serde_json::Value::Object(map) => map.keys().cloned().collect(),
        other => panic!("not a table: {other}"),
    }
}

/// Runs a scenario in process, cut to its first second.
fn run_briefly(scenario: &Scenario) -> RunResult {
    static ENGINE: OnceLock<mpc_function::Engine> = OnceLock::new();
    let engine = ENGINE
        .get_or_init(|| mpc_function::Engine::with_catalog(Default::default()).unwrap())
        .clone();
    let short = scenario
        .with_override("duration_s", toml::Value::Float(1.0))
        .unwrap();
    let options = RunOptions::in_process(&engine, 1);
    sim::run(&short, &Problems::new(engine), &options)
        .unwrap_or_else(|e| panic!("README scenario {:?} does not run: {e}", scenario.name()))
}

fn scenario_examples() -> Vec<Scenario> {
    let blocks = test_support::fenced_blocks(&section("## Scenario files"), "toml");
    assert!(
        blocks.len() >= 2,
        "the Scenario files section has its examples"
    );
    blocks
        .iter()
        .map(|text| {
            Scenario::from_toml(text, "harness/README.md", Path::new("."))
                .unwrap_or_else(|e| panic!("README scenario does not load: {e}\n{text}"))
        })
        .collect()
}

/// The README's scenario example called `name`.
fn example(name: &str) -> Scenario {
    scenario_examples()
        .into_iter()
        .find(|s| s.name() == name)
        .unwrap_or_else(|| panic!("the README has no scenario example {name:?}"))
}

#[test]
fn every_scenario_example_loads_and_runs() {
    for scenario in scenario_examples() {
        let run = run_briefly(&scenario);
        assert_eq!(run.rows.len(), 21, "{}: 0 to 1 s at 20 Hz", scenario.name());
    }
}

#[test]
fn the_full_example_uses_every_table_and_key() {
    let full = example("everything");
    let f = &full.file;
    assert!(f.seed.is_some() && f.plant.x0.is_some() && !f.plant.noise_std.is_empty());
    assert!(!f.plant.input_disturbance.is_empty() && !f.plant.input_noise_std.is_empty());
    assert!(!f.reference.steps.is_empty() && f.timing.accept_ms.is_some());
    let cloud = f.cloud.as_ref().expect("[cloud]");
    assert!(matches!(cloud.latency, LatencyModel::Bimodal { .. }));
    assert!(cloud.cold_start.is_some() && !cloud.outages.is_empty());
    assert!(cloud.wrong_answers.is_some() && cloud.request_loss > 0.0);
    assert!(f.edge.is_some());
    let config = full.controller_config("ball-and-beam").unwrap();
    assert_eq!(config.horizons, [6, 7, 8, 9, 10, 15], "\"6-10,15\"");
    // The smallest example takes the documented defaults.
    let small = example("lqr-only");
    assert_eq!(
        small.file.controller,
        controller_fmu::core::Settings::default()
    );
    assert_eq!(small.file.description, "");
    assert!(small.file.cloud.is_none() && small.file.edge.is_none());
}

#[test]
fn the_fragment_of_the_scenarios_section_is_a_valid_cloud_table() {
    let fragments = test_support::fenced_blocks(&section("## Scenarios"), "toml");
    assert!(!fragments.is_empty());
    for fragment in fragments {
        let text = format!(
            "name = \"fragment\"\nproblem = \"ball-and-beam\"\nduration_s = 1.0\n{fragment}"
        );
        let scenario = Scenario::from_toml(&text, "harness/README.md", Path::new("."))
            .unwrap_or_else(|e| panic!("{e}\n{text}"));
        run_briefly(&scenario);
    }
}

/// A scenario with every optional key present.
fn full_file() -> ScenarioFile {
    let node = NodeConfig {
        latency: LatencyModel::ZERO,
        exec: ExecModel::default(),
        request_loss: 0.0,
        response_loss: 0.0,
        cold_start: Some(ColdStart {
            probability: 0.0,
            extra_ms: 0.0,
        }),
        outages: vec![Window {
            start_s: 0.0,
            end_s: 1.0,
        }],
        wrong_answers: Some(WrongAnswers::default()),
    };
    ScenarioFile {
        name: "n".into(),
        description: String::new(),
        problem: "p".into(),
        duration_s: 1.0,
        seed: Some(1),
        plant: PlantSection {
            problem: Some("p".into()),
            x0: Some(vec![0.0]),
            noise_std: vec![0.0],
            input_disturbance: vec![0.0],
            input_noise_std: vec![0.0],
            fmu: Some("plant.fmu".into()),
            step_s: Some(0.01),
            inputs: Some(vec!["u[1]".into()]),
            outputs: Some(vec!["y[1]".into()]),
            states: Some(vec!["x[1]".into()]),
            start: [("x0[1]".to_string(), 0.0)].into(),
        },
        reference: ReferenceSection {
            initial: 0.0,
            steps: vec![Step {
                t_s: 0.0,
                value: 0.0,
            }],
        },
        controller: controller_fmu::core::Settings::default(),
        timing: TimingSection {
            accept_ms: Some(1.0),
        },
        cloud: Some(node.clone()),
        edge: Some(node),
    }
}

#[test]
fn the_key_tables_list_exactly_the_keys_of_a_scenario() {
    let file = full_file();
    let tables: BTreeSet<String> = [
        "plant",
        "reference",
        "controller",
        "timing",
        "cloud",
        "edge",
    ]
    .map(String::from)
    .into();
    let top: BTreeSet<String> = keys(&file).difference(&tables).cloned().collect();
    let cases = [
        ("### Top level", top),
        ("### `[plant]`: the true plant", keys(&file.plant)),
        (
            "### `[reference]`: the set-point of the first state",
            keys(&file.reference),
        ),
        (
            "### `[controller]`: the controller's settings",
            keys(&file.controller),
        ),
        ("### `[timing]`", keys(&file.timing)),
    ];
    for (heading, want) in cases {
        assert_eq!(
            table_keys(&first_table(&section(heading))),
            want,
            "{heading}"
        );
    }
    let node_table = first_table(&section("### `[cloud]` and `[edge]`: function nodes"));
    assert_eq!(
        table_keys(&node_table),
        keys(file.cloud.as_ref().unwrap()),
        "the [cloud]/[edge] table"
    );
    // The `wrong_answers` row names every key of its table.
    let wrong_row = node_table
        .lines()
        .find(|l| l.starts_with("| `wrong_answers`"))
        .unwrap();
    for key in keys(&WrongAnswers::default()) {
        assert!(
            wrong_row.contains(&format!("`{key}`")),
            "wrong_answers.{key}"
        );
    }
}

/// The `kind` of a latency model; a new model does not compile here until it is
/// documented below.
fn latency_kind(model: &LatencyModel) -> &'static str {
    match model {
        LatencyModel::Fixed { .. } => "fixed",
        LatencyModel::Lognormal(_) => "lognormal",
        LatencyModel::Bimodal { .. } => "bimodal",
        LatencyModel::Trace { .. } => "trace",
    }
}

/// The `kind` of an execution-time model, as [`latency_kind`].
fn exec_kind(model: &ExecModel) -> &'static str {
    match model {
        ExecModel::Paper { .. } => "paper",
        ExecModel::Measured { .. } => "measured",
        ExecModel::Fixed { .. } => "fixed",
    }
}

/// The kinds listed by the table that follows the line starting with `intro`, each with
/// the keys its row names.
fn kind_rows(text: &str, intro: &str) -> Vec<(String, String)> {
    text.lines()
        .skip_while(|l| !l.starts_with(intro))
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .filter_map(|l| {
            let rest = l.strip_prefix("| `")?;
            let (kind, rest) = rest.split_once('`')?;
            Some((kind.to_owned(), rest.to_owned()))
        })
        .filter(|(kind, _)| kind != "kind")
        .collect()
}

#[test]
fn the_kind_tables_list_every_model_with_its_keys() {
    let text = section("### `[cloud]` and `[edge]`: function nodes");
    let lognormal = Lognormal::PAPER_A;
    let latency = [
        LatencyModel::Fixed { ms: 0.0 },
        LatencyModel::Lognormal(lognormal),
        LatencyModel::Bimodal {
            weight_low: 0.5,
            low: lognormal,
            high: lognormal,
        },
        LatencyModel::Trace {
            file: PathBuf::from("t.csv"),
            column: Some("rtt_ms".into()),
            order: TraceOrder::Random,
        },
    ];
    let rows = kind_rows(&text, "`latency` kinds");
    assert_eq!(rows.len(), latency.len(), "{rows:?}");
    for (model, (kind, row)) in latency.iter().zip(&rows) {
        assert_eq!(latency_kind(model), kind);
        let value = serde_json::to_value(model).unwrap();
        assert_eq!(value["kind"], *kind);
        for key in keys(model).into_iter().filter(|k| k != "kind") {
            assert!(row.contains(&format!("`{key}`")), "latency {kind}: {key}");
        }
    }
    let exec = [
        ExecModel::Paper { ms_at_n20: 1.0 },
        ExecModel::Measured { factor: 1.0 },
        ExecModel::Fixed { ms: 0.0 },
    ];
    let rows = kind_rows(&text, "`exec` kinds");
    assert_eq!(rows.len(), exec.len(), "{rows:?}");
    for (model, (kind, row)) in exec.iter().zip(&rows) {
        assert_eq!(exec_kind(model), kind);
        for key in keys(model).into_iter().filter(|k| k != "kind") {
            assert!(row.contains(&format!("`{key}`")), "exec {kind}: {key}");
        }
    }
}

/// The column names that a README table of `section` lists (`a`, `b` in one row count
/// as two; `x1` ... `xn` stands for the indexed columns).
fn documented_columns(section_text: &str, intro: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in section_text
        .lines()
        .skip_while(|l| !l.starts_with(intro))
        .skip_while(|l| !l.starts_with("| column"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
    {
        let first = line.split('|').nth(1).unwrap_or("");
        out.extend(
            first
                .split(['`', ',', ' '])
                .filter(|w| !w.is_empty() && !matches!(*w, "..." | "(or" | ")"))
                .map(|w| w.trim_end_matches(')').to_owned()),
        );
    }
    out
}

#[test]
fn the_documented_csv_columns_are_the_ones_written() {
    let text = section("### The trajectory and invocation CSVs");
    let everything = example("everything");
    let run = run_briefly(&everything);

    let trajectory = harness::output::trajectory_csv(&run);
    let header: Vec<&str> = trajectory.lines().next().unwrap().split(',').collect();
    assert_eq!(
        header,
        ["t", "r", "x1", "x2", "x3", "u", "mode", "horizon", "beta"]
    );
    let documented = documented_columns(&text, "`<name>.csv`");
    assert_eq!(
        documented,
        [
            "t", "r", "x1", "xn", "u", "u1", "um", "mode", "horizon", "beta"
        ]
    );

    let invocations = harness::output::invocations_csv(&run);
    let header: Vec<&str> = invocations.lines().next().unwrap().split(',').collect();
    assert_eq!(
        documented_columns(&text, "`invocations/<name>.csv`"),
        header
    );
    assert!(
        invocations.lines().count() > 1,
        "the example invokes its nodes"
    );

    // The other headers, as the README spells them.
    let paper = section("### `harness paper --out DIR`");
    assert!(paper.contains(&format!("`{}`", harness::output::TABLE1_HEADER)));
    assert!(paper.contains(&format!("`{}`", harness::output::NONLINEAR_HEADER)));
    let sweep = section("### `harness sweep SCENARIO --out DIR`");
    let sweep_header = format!(
        "`parameter,value,seed,{}`",
        harness::sweep::SWEEP_METRICS.join(",")
    );
    assert!(sweep.contains(&sweep_header), "{sweep_header}");
    let probe = section("### `harness probe URL --out FILE`");
    assert!(probe.contains(&format!("`{}`", harness::trace::TRACE_HEADER)));
}

#[test]
fn the_documented_metrics_are_the_ones_in_summary_json() {
    let text = section("### `harness paper --out DIR`");
    let everything = example("everything");
    let metrics = harness::metrics::compute(&run_briefly(&everything));
    let value = serde_json::to_value(&metrics).unwrap();
    // Every key of the metrics, and of the nested objects whose keys are names (not
    // data such as horizons, groups or discard reasons).
    let keyed_by_data = [
        "horizon_groups",
        "horizon_fractions",
        "exec_ms_by_horizon",
        "discarded_by_reason",
    ];
    let mut wanted = BTreeSet::new();
    let mut add = |map: &serde_json::Map<String, serde_json::Value>| {
        for (key, v) in map {
            wanted.insert(key.clone());
            if keyed_by_data.contains(&key.as_str()) {
                continue;
            }
            let inner = match v {
                serde_json::Value::Object(m) => Some(m.clone()),
                serde_json::Value::Array(items) => {
                    items.first().and_then(|i| i.as_object().cloned())
                }
                _ => None,
            };
            if let Some(inner) = inner {
                for sub in inner.keys() {
                    wanted.insert(sub.clone());
                }
            }
        }
    };
    add(value.as_object().unwrap());
    wanted.remove("scenario");
    for key in wanted {
        assert!(
            text.contains(&format!("`{key}`")),
            "harness/README.md does not document the metric {key}"
        );
    }
}

#[test]
fn the_documented_summary_json_keys_are_the_ones_written() {
    let everything = example("everything")
        .with_override("duration_s", toml::Value::Float(1.0))
        .unwrap();
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let options = RunOptions::in_process(&engine, 1);
    let prepared =
        Arc::new(sim::Prepared::new(&everything, &Problems::new(engine.clone())).unwrap());
    let outcome = harness::results::Outcome::run(prepared, &options).unwrap();

    let row = |heading: &str, file: &str| -> String {
        section(heading)
            .lines()
            .find(|l| l.starts_with(&format!("| `{file}`")))
            .unwrap_or_else(|| panic!("{heading}: no row for {file}"))
            .to_owned()
    };
    let paper_row = row("### `harness paper --out DIR`", "summary.json");
    let entry = harness::files::outcome_json(&outcome);
    let mut wanted = keys(&entry);
    wanted.extend(keys(&entry["controller_stats"]));
    for key in &wanted {
        assert!(
            paper_row.contains(&format!("`{key}`")),
            "the paper's summary.json row does not name {key}"
        );
    }
    // The nonlinear section's entries: `plant` and the facts, with the keys of the
    // facts' objects (from a run whose ball leaves the beam, so that none is null).
    let nonlinear = harness::scenario::Scenario::builtin("nonlinear-assisted-linear-mpc").unwrap();
    let prepared = Arc::new(sim::Prepared::new(&nonlinear, &Problems::new(engine)).unwrap());
    let run = harness::results::Outcome::run(prepared, &options).unwrap();
    let entry = harness::files::nonlinear_json(&run);
    let mut wanted = keys(&entry);
    wanted.extend(keys(&entry["nonlinear"]));
    wanted.extend(keys(&entry["nonlinear"]["first_outside_x1"]));
    wanted.extend(keys(&entry["nonlinear"]["worst_prediction"]));
    for key in &wanted {
        assert!(
            paper_row.contains(&format!("`{key}`")),
            "the paper's summary.json row does not name {key}"
        );
    }
    let run_row = row("### `harness run SCENARIO --out DIR`", "summary.json");
    for key in keys(&harness::files::run_summary(&outcome)) {
        assert!(
            run_row.contains(&format!("`{key}`")),
            "the run's summary.json row does not name {key}"
        );
    }
}

#[test]
fn the_plant_fmu_example_is_a_valid_scenario() {
    let blocks = test_support::fenced_blocks(&section("## Your own plant as an FMU"), "toml");
    assert_eq!(blocks.len(), 1);
    let scenario = Scenario::from_toml(&blocks[0], "harness/README.md", Path::new("."))
        .unwrap_or_else(|e| panic!("{e}\n{}", blocks[0]));
    let plant = &scenario.file.plant;
    assert_eq!(plant.fmu.as_deref(), Some("MyProcess.fmu"));
    assert_eq!(plant.states.as_ref().map(Vec::len), Some(3));
    assert_eq!(plant.start.get("r0"), Some(&0.1));
}
