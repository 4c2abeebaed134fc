//! Expressions from an untrusted spec: every limit of `plant_model::expr` ("Limits") at
//! its value is accepted, designed and evaluated, and one past it is refused with a
//! message naming the limit and the column, each on a thread with a 2 MiB stack (a
//! spawned thread's default) so that an unbounded recursion would abort the test.

use std::time::{Duration, Instant};

use plant_model::expr::{Expr, MAX_DEPTH, MAX_SPEC_TERMS, MAX_TERMS, MAX_TEXT_BYTES, Symbols};
use plant_model::{Design, ProblemSpec, RawSpec, SpecError, catalog};

/// `f` on a thread with a 2 MiB stack.
fn on_small_stack<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::Builder::new()
        .stack_size(2 << 20)
        .spawn(f)
        .expect("a thread")
        .join()
        .expect("the thread did not panic")
}

fn ball_and_beam() -> RawSpec {
    catalog::raw("ball-and-beam-nonlinear").expect("in the catalog")
}

/// The ball and beam with `f[i] = text`.
fn with_f(i: usize, text: &str) -> RawSpec {
    let mut raw = ball_and_beam();
    raw.dynamics.as_mut().expect("nonlinear").f[i] = text.to_owned();
    raw
}

/// The terms of `text` (every token but a parenthesis), counted independently of the
/// parser: numbers and names as maximal runs, each operator one.
fn terms(text: &str) -> usize {
    let mut count = 0;
    let mut in_word = false;
    for c in text.chars() {
        let word = c.is_ascii_alphanumeric() || c == '_' || c == '.';
        if word && !in_word {
            count += 1;
        }
        in_word = word;
        if "+-*/^".contains(c) {
            count += 1;
        }
    }
    count
}

/// `text` padded with groups `+(0+...+0)` of 32 zeros (and a leading `+` for parity) to
/// exactly `target` terms, without adding more than 34 levels.
fn pad(text: &str, target: usize) -> String {
    let mut out = format!("({text})");
    if (target - terms(&out)) % 2 == 1 {
        out.insert(0, '+');
    }
    while terms(&out) < target {
        let zeros = ((target - terms(&out)) / 2).min(32);
        out.push_str("+(0");
        out.push_str(&"+0".repeat(zeros - 1));
        out.push(')');
    }
    assert_eq!(terms(&out), target, "{out}");
    out
}

/// The field error of `raw`, as `(field, message)`.
fn refused(raw: RawSpec) -> (String, String) {
    match on_small_stack(move || ProblemSpec::from_raw(&raw)) {
        Err(e @ SpecError::Field { .. }) => {
            (e.field_name().unwrap_or("").to_owned(), e.to_string())
        }
        Err(e) => panic!("expected a field error, got {e}"),
        Ok(_) => panic!("the spec was accepted"),
    }
}

/// Reads, designs and evaluates `raw` on a 2 MiB stack, through every walk over its
/// expressions: the parse, the tapes and their derivatives, the check at the operating
/// point, the robust design (interval enclosures), the fingerprint (canonical form),
/// the tree by `f64`, dual and second-order dual numbers, the tapes, `Clone`,
/// `PartialEq`, `Debug` and `Drop`.
fn accepted(raw: RawSpec) {
    on_small_stack(move || {
        let spec = ProblemSpec::from_raw(&raw).unwrap_or_else(|e| panic!("refused: {e}"));
        let d = spec.dynamics.clone().expect("nonlinear");
        let again = ProblemSpec::from_raw(&spec.to_raw()).expect("written back, read again");
        assert_eq!(again.fingerprint(), spec.fingerprint());
        let (x, u, w) = ([0.01, -0.02, 0.03], [0.1], [1.0, -0.5, 2.0]);
        let tree = d.step::<f64>(&x, &u);
        let mut ws = d.workspace();
        assert_eq!(d.step_in(&mut ws, &x, &u), &tree[..], "the tape's bits");
        let dual = d.step_hessian_dual(&x, &u, &w).expect("4 variables");
        let tape = d.step_hessian(&x, &u, &w).expect("4 variables");
        assert_eq!(tape.f, tree, "the tape's bits");
        assert!((&dual.a - &tape.a).amax() <= 1e-9 * (1.0 + dual.a.amax()));
        let copy = spec.clone();
        assert_eq!(copy, spec);
        assert!(format!("{copy:?}").len() > 100);
        drop(copy);
        let design = Design::new(spec).unwrap_or_else(|e| panic!("no design: {e}"));
        assert!(design.terminal.is_some());
    });
}

#[track_caller]
fn assert_refused(raw: RawSpec, field: &str, words: &[&str]) {
    let (f, message) = refused(raw);
    assert_eq!(f, field, "{message}");
    for w in words {
        assert!(message.contains(w), "{w:?} not in {message:?}");
    }
}

fn too_deep_at(column: usize) -> [String; 2] {
    [
        format!("at column {column}: "),
        format!("nested more than {MAX_DEPTH} levels deep"),
    ]
}

#[track_caller]
fn assert_too_deep(text: &str, column: usize) {
    let words = too_deep_at(column);
    assert_refused(
        with_f(0, text),
        "dynamics.f[0]",
        &[words[0].as_str(), words[1].as_str()],
    );
}

#[test]
fn the_limits_have_their_documented_values() {
    assert_eq!(MAX_DEPTH, 128);
    assert_eq!(MAX_TERMS, 4096);
    assert_eq!(MAX_SPEC_TERMS, 16_384);
    assert_eq!(MAX_TEXT_BYTES, 65_536);
}

#[test]
fn nested_parentheses_at_the_limit_and_one_past() {
    // `v` is one level, each pair of parentheses one more.
    let at = format!(
        "{}v{}",
        "(".repeat(MAX_DEPTH - 1),
        ")".repeat(MAX_DEPTH - 1)
    );
    accepted(with_f(0, &at));
    let past = format!("{}v{}", "(".repeat(MAX_DEPTH), ")".repeat(MAX_DEPTH));
    // Refused at the `v`, the level past the limit, before the parser goes deeper.
    assert_too_deep(&past, MAX_DEPTH + 1);
    // 2000 pairs (this aborted the process): refused at the same place.
    let deep = format!("{}v{}", "(".repeat(2000), ")".repeat(2000));
    assert_too_deep(&deep, MAX_DEPTH + 1);
}

#[test]
fn a_chain_of_signs_at_the_limit_and_one_past() {
    // 126 minus signs around `(v)`: v again, 128 levels.
    let at = format!("{}(v)", "-".repeat(MAX_DEPTH - 2));
    accepted(with_f(0, &at));
    // One more sign: the `v` inside, on the 129th level, is refused.
    let past = format!("{}(v)", "-".repeat(MAX_DEPTH - 1));
    assert_too_deep(&past, MAX_DEPTH + 1);
    // 20 000 signs (this aborted the process) have too many terms to be parsed at all.
    assert_refused(
        with_f(0, &format!("{}v", "-".repeat(20_000))),
        "dynamics.f[0]",
        &[
            &format!("at column {}: ", MAX_TERMS + 1),
            &format!("more than {MAX_TERMS} terms"),
        ],
    );
    // Unary plus signs are levels too (they recurse as the minus signs do).
    assert_too_deep(&format!("{}v", "+".repeat(MAX_DEPTH)), MAX_DEPTH + 1);
}

#[test]
fn a_chain_of_powers_at_the_limit_and_one_past() {
    // v^1^1^...^1 = v^(1^(1^...)) = v: each `^` is a level.
    let at = format!("v{}", "^1".repeat(MAX_DEPTH - 1));
    accepted(with_f(0, &at));
    let past = format!("v{}", "^1".repeat(MAX_DEPTH));
    // The innermost `1`, after the 128th `^`, is the level past the limit.
    assert_too_deep(&past, 2 * MAX_DEPTH + 1);
    // 10 000 of them (this aborted the process): too many terms.
    assert_refused(
        with_f(0, &format!("v{}", "^1".repeat(10_000))),
        "dynamics.f[0]",
        &[&format!("more than {MAX_TERMS} terms")],
    );
    // A variable exponent nests as deep: v^(v^(...)).
    let variable = format!("{}r{}", "r^(".repeat(64), ")".repeat(64));
    let (field, message) = refused(with_f(0, &variable));
    assert_eq!(field, "dynamics.f[0]");
    assert!(message.contains("levels deep"), "{message}");
}

#[test]
fn nested_function_calls_at_the_limit_and_one_past() {
    // v + 0.001 sin(sin(...sin(r))): the sum, the product and `r` are 3 levels, each
    // call one more.
    let nest = |calls: usize| format!("v + 0.001*{}r{}", "sin(".repeat(calls), ")".repeat(calls));
    accepted(with_f(0, &nest(MAX_DEPTH - 3)));
    // One call more: the calls and the product fit, the sum (its `+` at column 3)
    // would be the 129th level.
    assert_too_deep(&nest(MAX_DEPTH - 2), 3);
    // Calls nested past the limit are refused at the call that opens the 129th level.
    let deep = format!(
        "{}r{}",
        "sin(".repeat(MAX_DEPTH + 5),
        ")".repeat(MAX_DEPTH + 5)
    );
    assert_too_deep(&deep, 4 * MAX_DEPTH + 1);
    // 10 000 nested calls (this aborted the process): too many terms.
    let (_, message) = refused(with_f(0, &nest(10_000)));
    assert!(
        message.contains(&format!("more than {MAX_TERMS} terms")),
        "{message}"
    );
}

#[test]
fn a_long_sum_at_the_limit_and_one_past() {
    // v + 0 + 0 + ...: a sum is evaluated left to right, one level per term.
    let at = format!("v{}", "+0".repeat(MAX_DEPTH - 1));
    accepted(with_f(0, &at));
    let past = format!("v{}", "+0".repeat(MAX_DEPTH));
    // Refused at the `+` that would make the 129th level.
    assert_too_deep(&past, 2 * MAX_DEPTH);
    // 100 000 `+0` (this took huge memory): the text is too long.
    assert_refused(
        with_f(0, &format!("v{}", "+0".repeat(100_000))),
        "dynamics.f[0]",
        &[
            &format!("at column {}: ", MAX_TEXT_BYTES + 1),
            "200001 bytes long",
            &format!("more than the limit of {MAX_TEXT_BYTES} bytes"),
        ],
    );
}

#[test]
fn the_terms_of_one_expression_at_the_limit_and_one_past() {
    // Grouped by parentheses, 4096 terms stay 100 levels deep.
    let at = pad("v", MAX_TERMS);
    accepted(with_f(0, &at));
    // Two more terms: refused at the first term past the limit, the `*`.
    let past = format!("{at}*1");
    let column = at.chars().count() + 1;
    assert_refused(
        with_f(0, &past),
        "dynamics.f[0]",
        &[
            &format!("at column {column}: "),
            &format!("more than {MAX_TERMS} terms"),
        ],
    );
}

#[test]
fn the_terms_of_a_spec_at_the_limit_and_one_past() {
    let model = ball_and_beam().dynamics.expect("nonlinear");
    let mut raw = ball_and_beam();
    raw.dynamics.as_mut().expect("nonlinear").f =
        model.f.iter().map(|f| pad(f, MAX_TERMS)).collect();
    // The true plant: the same physics; together MAX_SPEC_TERMS terms.
    let mut plant = model.clone();
    let rest: usize = plant.f[1..].iter().map(|f| terms(f)).sum();
    plant.f[0] = pad("v", MAX_SPEC_TERMS - 3 * MAX_TERMS - rest);
    raw.plant = Some(plant_model::spec::RawPlant {
        a: None,
        b: None,
        dynamics: Some(plant.clone()),
    });
    let start = Instant::now();
    accepted(raw.clone());
    let elapsed = start.elapsed();
    // 11 s in release on 2 cores, nearly all of it the robust design (interval
    // enclosures of the 12 288 terms of the model); a debug build takes ten times longer.
    assert!(
        cfg!(debug_assertions) || elapsed < Duration::from_secs(60),
        "{elapsed:?} to read and design the largest spec"
    );
    // Two terms more in the plant's last expression: refused, naming it.
    plant.f[2] = format!("{}*1", plant.f[2]);
    raw.plant = Some(plant_model::spec::RawPlant {
        a: None,
        b: None,
        dynamics: Some(plant),
    });
    assert_refused(
        raw,
        "plant.dynamics.f[2]",
        &[
            &format!("{} terms up to this one", MAX_SPEC_TERMS + 2),
            &format!("more than the limit of {MAX_SPEC_TERMS} for one spec"),
        ],
    );
}

#[test]
fn the_text_of_one_expression_at_the_limit_and_one_past() {
    // `v` and spaces: exactly MAX_TEXT_BYTES bytes.
    let at = format!("v{}", " ".repeat(MAX_TEXT_BYTES - 1));
    accepted(with_f(0, &at));
    let past = format!("{at} ");
    assert_refused(
        with_f(0, &past),
        "dynamics.f[0]",
        &[
            &format!("at column {}: ", MAX_TEXT_BYTES + 1),
            &format!("{} bytes long", MAX_TEXT_BYTES + 1),
        ],
    );
    // A megabyte: refused as fast, without its tokens.
    let start = Instant::now();
    let (_, message) = refused(with_f(1, &"r".repeat(1 << 20)));
    assert!(message.contains("1048576 bytes long"), "{message}");
    assert!(
        start.elapsed() < Duration::from_secs(1),
        "{:?}",
        start.elapsed()
    );
    // The column counts characters, not bytes.
    let wide = format!("v+{}", "é".repeat(MAX_TEXT_BYTES / 2));
    let (_, message) = refused(with_f(0, &wide));
    assert!(
        message.contains(&format!("at column {}: ", 2 + (MAX_TEXT_BYTES - 2) / 2 + 1)),
        "{message}"
    );
}

#[test]
fn the_parser_alone_refuses_before_recursing_on_a_small_stack() {
    // The expression module by itself: the same refusals without a spec around it.
    let states = ["x".to_string()];
    let inputs = ["u".to_string()];
    let check = |text: String| {
        let (states, inputs) = (states.clone(), inputs.clone());
        on_small_stack(move || {
            let symbols = Symbols {
                states: &states,
                inputs: &inputs,
                parameters: &[],
            };
            Expr::parse(&text, symbols).map(|e| e.eval::<f64>(&[0.5, 0.25]))
        })
    };
    for (text, ok) in [
        (format!("{}x{}", "(".repeat(127), ")".repeat(127)), true),
        (format!("{}x{}", "(".repeat(128), ")".repeat(128)), false),
        (format!("{}x", "-".repeat(127)), true),
        (format!("{}x", "-".repeat(128)), false),
        (format!("x{}", "*u".repeat(127)), true),
        (format!("x{}", "*u".repeat(128)), false),
        (format!("{}x{}", "abs(".repeat(127), ")".repeat(127)), true),
        (format!("{}x{}", "abs(".repeat(128), ")".repeat(128)), false),
    ] {
        let result = check(text.clone());
        assert_eq!(result.is_ok(), ok, "{}...: {result:?}", &text[..20]);
        if let Err(e) = result {
            assert!(e.message.contains("128 levels deep"), "{e}");
        }
    }
}
