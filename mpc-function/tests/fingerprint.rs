//! Every response names the spec it was solved for (`fingerprint`), for named and
//! inline problems alike, whatever the request claims; requests without one (older
//! clients) are answered as before.

use mpc_function::{Engine, EngineConfig};
use mpc_protocol::SolveRequest;
use plant_model::catalog;

fn engine() -> Engine {
    Engine::with_catalog(EngineConfig::default()).unwrap()
}

#[test]
fn a_named_problem_answers_with_its_specs_fingerprint() {
    let want = catalog::get("paper-example").unwrap().fingerprint();
    for fingerprint in [
        None,
        Some(want.clone()),
        Some(format!("sha256:{}", "0".repeat(64))),
    ] {
        let response = engine()
            .solve(&SolveRequest {
                problem: Some("paper-example".into()),
                state: vec![1.0, 0.1],
                horizons: vec![5],
                fingerprint,
                ..SolveRequest::default()
            })
            .unwrap();
        assert_eq!(response.fingerprint.as_deref(), Some(want.as_str()));
        assert_eq!(response.results.len(), 1);
    }
}

#[test]
fn an_inline_spec_answers_with_the_inline_specs_fingerprint() {
    let mut spec = catalog::get("paper-example").unwrap();
    spec.name = "my-skewed-plant".into();
    spec.b *= 1.3;
    let response = engine()
        .solve(&SolveRequest {
            spec: Some(serde_json::from_str(&spec.to_json()).unwrap()),
            state: vec![1.0, 0.1],
            horizons: vec![5],
            ..SolveRequest::default()
        })
        .unwrap();
    assert_eq!(response.fingerprint, Some(spec.fingerprint()));
    assert_ne!(
        response.fingerprint,
        Some(catalog::get("paper-example").unwrap().fingerprint())
    );
}

#[test]
fn the_fingerprint_is_on_the_wire_only_when_known() {
    let request: SolveRequest =
        serde_json::from_str(r#"{"problem":"paper-example","state":[1,0.1],"horizons":[5]}"#)
            .unwrap();
    assert_eq!(request.fingerprint, None);
    let json = serde_json::to_value(engine().solve(&request).unwrap()).unwrap();
    let text = json["fingerprint"].as_str().unwrap();
    assert!(text.starts_with("sha256:") && text.len() == 71, "{text}");
}
