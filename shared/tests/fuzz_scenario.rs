//! Fuzzing the scenario parser and validator: no input may panic, and an accepted scenario must
//! be usable (finite paths that evaluate everywhere).
//!
//! Two generators: arbitrary JSON trees, and structured mutations of every bundled scenario
//! (replace, delete or duplicate the value at a random JSON path; numbers drawn from extremes
//! such as 0, -0, 1e300, 1e-300). Scale with `PROPTEST_CASES`; the coverage-guided target in
//! `shared/fuzz/` (cargo-fuzz, nightly) runs the same property.

use kinofleet_shared::Fleet;
use proptest::prelude::*;
use serde_json::Value;

fn scenario_texts() -> Vec<String> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios");
    let mut texts: Vec<String> = std::fs::read_dir(dir)
        .expect("tests/scenarios")
        .map(|e| std::fs::read_to_string(e.expect("entry").path()).expect("readable"))
        .collect();
    texts.sort();
    texts
}

/// Runs the loader; if it accepts, exercises every path.
fn load_and_use(text: &str) {
    if let Ok(fleet) = Fleet::from_json(text) {
        for (_, body) in fleet.bodies() {
            let length = body.path.length();
            assert!(length.is_finite() && length > 0.0);
            for k in 0..=16 {
                let pose = body.path.pose_at(length * k as f64 / 16.0);
                assert!(
                    pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite(),
                    "{}: pose {pose:?} at s = {} of {length}\n{text}",
                    body.id,
                    length * k as f64 / 16.0
                );
            }
        }
    }
}

fn json_leaf() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        prop_oneof![
            Just(0.0),
            Just(-0.0),
            Just(1e300),
            Just(-1e300),
            Just(1e-300),
            Just(f64::MAX),
            -100.0f64..100.0,
        ]
        .prop_map(|x| serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)),
        any::<i64>().prop_map(|x| Value::Number(x.into())),
        prop_oneof![
            Just("kinofleet-scenario/1".to_string()),
            Just("line".to_string()),
            "[a-z_]{0,12}".prop_map(String::from),
        ]
        .prop_map(Value::String),
    ]
}

fn json_tree() -> impl Strategy<Value = Value> {
    json_leaf().prop_recursive(4, 64, 8, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..8).prop_map(Value::Array),
            prop::collection::btree_map(
                prop_oneof![
                    Just("format".to_string()),
                    Just("robots".to_string()),
                    Just("path".to_string()),
                    Just("segments".to_string()),
                    Just("footprint".to_string()),
                    "[a-z_]{1,10}".prop_map(String::from),
                ],
                inner,
                0..6
            )
            .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// Every JSON pointer into `v`.
fn pointers(v: &Value, prefix: String, out: &mut Vec<String>) {
    match v {
        Value::Object(map) => {
            for (k, child) in map {
                let p = format!("{prefix}/{k}");
                out.push(p.clone());
                pointers(child, p, out);
            }
        }
        Value::Array(list) => {
            for (i, child) in list.iter().enumerate() {
                let p = format!("{prefix}/{i}");
                out.push(p.clone());
                pointers(child, p, out);
            }
        }
        _ => {}
    }
}

#[derive(Debug, Clone)]
enum Mutation {
    Replace(Value),
    Delete,
    Duplicate,
}

fn mutate(doc: &mut Value, pointer: &str, m: &Mutation) {
    let Some((parent, key)) = pointer.rsplit_once('/') else {
        return;
    };
    let Some(parent) = doc.pointer_mut(parent) else {
        return;
    };
    match (parent, m) {
        (Value::Object(map), Mutation::Replace(v)) => {
            map.insert(key.to_string(), v.clone());
        }
        (Value::Object(map), _) => {
            map.remove(key);
        }
        (Value::Array(list), m) => {
            let Ok(i) = key.parse::<usize>() else { return };
            if i >= list.len() {
                return;
            }
            match m {
                Mutation::Replace(v) => list[i] = v.clone(),
                Mutation::Delete => {
                    list.remove(i);
                }
                Mutation::Duplicate => {
                    let copy = list[i].clone();
                    list.insert(i, copy);
                }
            }
        }
        _ => {}
    }
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => json_leaf().prop_map(Mutation::Replace),
        1 => json_tree().prop_map(Mutation::Replace),
        1 => Just(Mutation::Delete),
        1 => Just(Mutation::Duplicate),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_json_never_panics(doc in json_tree()) {
        load_and_use(&doc.to_string());
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        load_and_use(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn mutated_scenarios_never_panic(
        which in any::<prop::sample::Index>(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), mutation()), 1..4),
    ) {
        let texts = scenario_texts();
        let mut doc: Value = serde_json::from_str(&texts[which.index(texts.len())]).expect("bundled scenario");
        for (at, m) in &edits {
            let mut all = Vec::new();
            pointers(&doc, String::new(), &mut all);
            if all.is_empty() {
                break;
            }
            let pointer = all[at.index(all.len())].clone();
            mutate(&mut doc, &pointer, m);
        }
        load_and_use(&doc.to_string());
    }
}
