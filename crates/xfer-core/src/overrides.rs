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
    Invalid {
        key: String,
        message: String,
        valid: String,
    },
}

/// The fields a struct's `Deserialize` declares (also those its
/// `Serialize` leaves out, e.g. with `skip_serializing_if`), found by asking
/// it to deserialise from a probe that only records the field list.
fn declared_fields<T: DeserializeOwned>() -> Option<&'static [&'static str]> {
    use serde::de::{self, Visitor};
    struct Probe<'a>(&'a mut Option<&'static [&'static str]>);
    impl<'de> serde::Deserializer<'de> for Probe<'_> {
        type Error = de::value::Error;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Self::Error> {
            Err(de::Error::custom("not a struct"))
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Self::Error> {
            *self.0 = Some(fields);
            Err(de::Error::custom("probed"))
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf option unit
            unit_struct newtype_struct seq tuple tuple_struct map enum identifier ignored_any
        }
    }
    let mut out = None;
    let _ = T::deserialize(Probe(&mut out));
    out
}

/// The keys of a settings struct, in declaration order.
pub fn keys<T: Serialize + DeserializeOwned>(value: &T) -> Vec<String> {
    if let Some(fields) = declared_fields::<T>() {
        return fields.iter().map(|f| f.to_string()).collect();
    }
    match serde_yaml::to_value(value) {
        Ok(serde_yaml::Value::Mapping(m)) => m
            .keys()
            .filter_map(|k| k.as_str().map(str::to_owned))
            .collect(),
        _ => Vec::new(),
    }
}

/// Sets one key of `value` to a YAML value.
pub fn set<T: Serialize + DeserializeOwned>(
    value: T,
    key: &str,
    new: serde_yaml::Value,
) -> Result<T, OverrideError> {
    let invalid = |message: String, v: &T| OverrideError::Invalid {
        key: key.to_owned(),
        message,
        valid: keys(v).join(", "),
    };
    let mut map = match serde_yaml::to_value(&value) {
        Ok(serde_yaml::Value::Mapping(m)) => m,
        _ => return Err(invalid("these settings are not a mapping".into(), &value)),
    };
    map.insert(serde_yaml::Value::String(key.to_owned()), new);
    serde_yaml::from_value(serde_yaml::Value::Mapping(map))
        .map_err(|e| invalid(e.to_string(), &value))
}

/// Applies `KEY=VALUE` pairs to `value`, in order.
pub fn apply<'a, T: Serialize + DeserializeOwned>(
    mut value: T,
    pairs: impl IntoIterator<Item = &'a str>,
) -> Result<T, OverrideError> {
    for pair in pairs {
        let (key, text) = pair
            .split_once('=')
            .ok_or_else(|| OverrideError::Malformed(pair.to_owned()))?;
        let key = key.trim();
        let parsed: serde_yaml::Value =
            serde_yaml::from_str(text).map_err(|e| OverrideError::Invalid {
                key: key.to_owned(),
                message: e.to_string(),
                valid: keys(&value).join(", "),
            })?;
        value = set(value, key, parsed)?;
    }
    Ok(value)
}
