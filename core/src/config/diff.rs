//! Where two run configurations differ: the check that a resumed run is the same run.

use super::RunConfig;

/// One field that differs between two configs: its dotted key and both values (TOML-like text).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldDifference {
    /// Dotted key, e.g. `ppo.lr`.
    pub field: String,
    /// The first config's value (`absent` where it has none).
    pub left: String,
    /// The second config's value.
    pub right: String,
}

impl RunConfig {
    /// The first field (in serialisation order) where `self` and `other` differ, skipping the
    /// dotted keys in `ignore`; `None` when they agree everywhere else.
    pub fn first_difference(&self, other: &RunConfig, ignore: &[&str]) -> Option<FieldDifference> {
        let left = serde_json::to_value(self).expect("configs serialise");
        let right = serde_json::to_value(other).expect("configs serialise");
        first_difference(&left, &right, "", ignore)
    }
}

fn first_difference(
    left: &serde_json::Value,
    right: &serde_json::Value,
    prefix: &str,
    ignore: &[&str],
) -> Option<FieldDifference> {
    use serde_json::Value;
    if ignore.contains(&prefix) {
        return None;
    }
    match (left, right) {
        (Value::Object(l), Value::Object(r)) => {
            let mut keys: Vec<&String> = l.keys().collect();
            keys.extend(r.keys().filter(|k| !l.contains_key(*k)));
            keys.into_iter().find_map(|k| {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                let absent = Value::Null;
                first_difference(
                    l.get(k).unwrap_or(&absent),
                    r.get(k).unwrap_or(&absent),
                    &key,
                    ignore,
                )
            })
        }
        (l, r) if l == r => None,
        (l, r) => Some(FieldDifference {
            field: prefix.to_owned(),
            left: show(l),
            right: show(r),
        }),
    }
}

fn show(v: &serde_json::Value) -> String {
    if v.is_null() {
        "absent".to_owned()
    } else {
        v.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mode::Mode;

    #[test]
    fn the_first_differing_field_is_named_with_both_values() {
        let a = RunConfig::preset("lava-2", Mode::Pegmarl);
        let mut b = a.clone();
        assert_eq!(a.first_difference(&b, &[]), None);
        b.total_env_steps += 1;
        b.ppo.lr = 0.5;
        let d = a.first_difference(&b, &["total_env_steps"]).unwrap();
        assert_eq!(d.field, "ppo.lr");
        assert_eq!((d.left.as_str(), d.right.as_str()), ("0.001", "0.5"));
        assert_eq!(a.first_difference(&b, &["total_env_steps", "ppo"]), None);
        b.demos = Some("demos/x".into());
        let d = a.first_difference(&b, &["total_env_steps", "ppo"]).unwrap();
        assert_eq!((d.field.as_str(), d.left.as_str()), ("demos", "absent"));
    }
}
