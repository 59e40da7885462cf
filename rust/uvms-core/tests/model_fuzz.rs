//! Property tests of the TOML model loader: any edit of a preset file loads, or fails with
//! an error that names where (a key or a line), and never panics; a model that loads has
//! finite dynamics at rest. `PROPTEST_CASES=100000 cargo test --test model_fuzz` runs long.

use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use uvms_core::dynamics::{self, kinematics};
use uvms_core::model::{presets::preset_text, Model};
use uvms_core::Data;

fn preset() -> &'static str {
    preset_text("paper-planar").expect("preset")
}

/// Byte offsets of every number in the preset text.
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && i + 1 < b.len() && b[i + 1].is_ascii_digit());
        let after_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !after_word {
            let j = (i + 1..b.len())
                .find(|&j| !(b[j].is_ascii_digit() || b"+-.eE".contains(&b[j])))
                .unwrap_or(b.len());
            out.push((i, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn check(text: &str) {
    match Model::from_toml_str(text, "fuzz.toml") {
        Ok(model) => {
            // It loads: its dynamics at rest are finite (or it is a model with no arm).
            let q = vec![0.0; model.njoints()];
            let mut data = Data::new(&model);
            kinematics::update(
                &model,
                &mut data,
                &Vector3::zeros(),
                &Matrix3::identity(),
                &q,
            );
            dynamics::crba(&model, &mut data);
            assert!(
                data.mass.iter().all(|x| x.is_finite()),
                "a loaded model with a non-finite M"
            );
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains('`') || msg.contains("line") || msg.contains("fuzz.toml"),
                "an error that names neither a key nor a line: {msg}"
            );
        }
    }
}

fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|x| format!("{x:e}")),
        (-10.0f64..10.0).prop_map(|x| format!("{x}")),
        any::<i64>().prop_map(|x| x.to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("1e-300".to_string()),
        Just("1e300".to_string()),
        Just("0".to_string()),
        Just("\"text\"".to_string()),
        Just("[]".to_string()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn any_number_replaced_loads_or_names_its_key(k in any::<prop::sample::Index>(), x in number()) {
        let text = preset();
        let spans = number_spans(text);
        let (a, b) = spans[k.index(spans.len())];
        check(&format!("{}{}{}", &text[..a], x, &text[b..]));
    }

    #[test]
    fn any_bytes_changed_never_panic(edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8)) {
        let mut bytes = preset().as_bytes().to_vec();
        for (at, byte) in edits {
            let i = at.index(bytes.len());
            bytes[i] = byte;
        }
        if let Ok(text) = std::str::from_utf8(&bytes) {
            let _ = Model::from_toml_str(text, "fuzz.toml");
        }
    }

    #[test]
    fn any_line_deleted_loads_or_names_its_key(k in any::<prop::sample::Index>()) {
        let lines: Vec<&str> = preset().lines().collect();
        let drop = k.index(lines.len());
        let text: Vec<&str> = lines.iter().enumerate().filter(|(i, _)| *i != drop).map(|(_, l)| *l).collect();
        check(&text.join("\n"));
    }
}
