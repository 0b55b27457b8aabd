//! `KEY=VALUE` overrides for any settings struct that serde can map: the
//! struct is turned into a YAML mapping, the keys are replaced (values
//! parsed as YAML scalars), and it is read back, so unknown keys and wrong
//! types are caught by the struct's own `deny_unknown_fields` and types.
use serde::de::DeserializeOwned;
use serde::Serialize;

/// A bad override.
#[derive(Debug, thiserror::Error)]
pub enum OverrideError {
    #[error("cannot apply `{0}`\n  (hint: write KEY=VALUE, e.g. arrival_probability=0.3)")]
    Malformed(String),
    #[error("cannot set `{key}`: {message}\n  (hint: valid keys are {valid})")]
    Invalid { key: String, message: String, valid: String },
}

/// The keys of a settings struct, in declaration order.
pub fn keys<T: Serialize>(value: &T) -> Vec<String> {
    match serde_yaml::to_value(value) {
        Ok(serde_yaml::Value::Mapping(m)) => m.keys().filter_map(|k| k.as_str().map(str::to_owned)).collect(),
        _ => Vec::new(),
    }
}

/// Sets one key of `value` to a YAML value.
pub fn set<T: Serialize + DeserializeOwned>(value: T, key: &str, new: serde_yaml::Value) -> Result<T, OverrideError> {
    let invalid = |message: String, v: &T| OverrideError::Invalid { key: key.to_owned(), message, valid: keys(v).join(", ") };
    let mut map = match serde_yaml::to_value(&value) {
        Ok(serde_yaml::Value::Mapping(m)) => m,
        _ => return Err(invalid("these settings are not a mapping".into(), &value)),
    };
    map.insert(serde_yaml::Value::String(key.to_owned()), new);
    serde_yaml::from_value(serde_yaml::Value::Mapping(map)).map_err(|e| invalid(e.to_string(), &value))
}

/// Applies `KEY=VALUE` pairs to `value`, in order.
pub fn apply<'a, T: Serialize + DeserializeOwned>(
    mut value: T,
    pairs: impl IntoIterator<Item = &'a str>,
) -> Result<T, OverrideError> {
    for pair in pairs {
        let (key, text) = pair.split_once('=').ok_or_else(|| OverrideError::Malformed(pair.to_owned()))?;
        let key = key.trim();
        let parsed: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| OverrideError::Invalid {
            key: key.to_owned(),
            message: e.to_string(),
            valid: keys(&value).join(", "),
        })?;
        value = set(value, key, parsed)?;
    }
    Ok(value)
}
