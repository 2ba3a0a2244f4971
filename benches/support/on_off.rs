//! `on|off` option values for the benchmarks.

/// Parses the value of an `on|off` option; `option` names it in the error.
pub fn on_off(option: &str, value: &str) -> Result<bool, String> {
    match value {
        "on" => Ok(true),
        "off" => Ok(false),
        other => Err(format!("{option} takes on or off, not {other:?}")),
    }
}
