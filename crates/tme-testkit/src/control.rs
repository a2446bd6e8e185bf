//! Control configurations for tests: the arm and hand channels every test shares,
//! with the keys a test is about.

use serde_json::{json, Value};

/// A control configuration document at `rate_hz`: outputs 0 and 1 drive the arm
/// (threshold 0.2, gain 0.5, at most 0.25), 2 and 3 the hand (threshold 0.2, gain
/// 1.5, at most 1 per second); every key of `extra` (an object) is added at the top
/// level.
///
/// ```
/// let text = tme_testkit::control_config(100.0, serde_json::json!({"holding": null}));
/// assert!(text.contains("\"rate_hz\":100.0") && text.contains("\"holding\":null"));
/// ```
pub fn control_config(rate_hz: f64, extra: Value) -> String {
    let mut v = json!({
        "rate_hz": rate_hz,
        "arm": {
            "forward":  {"output": 0, "threshold": 0.2, "gain": 0.5},
            "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
            "max_velocity": 0.25
        },
        "hand": {
            "close": {"output": 2, "threshold": 0.2, "gain": 1.5},
            "open":  {"output": 3, "threshold": 0.2, "gain": 1.5},
            "max_rate": 1.0
        }
    });
    if let (Some(top), Value::Object(more)) = (v.as_object_mut(), extra) {
        top.extend(more);
    }
    v.to_string()
}
