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

/// Why a config cannot continue the run of another ([`RunConfig::resume_mismatch`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ResumeMismatch {
    /// A field other than the budget differs.
    Field(FieldDifference),
    /// The budget would shrink.
    Shorter {
        /// The run's own `total_env_steps`.
        own: u64,
        /// The requested one.
        requested: u64,
    },
}

/// Settings a resumed run may change freely: how many threads do the same work, and how many
/// actors collect the batch (`actors.count`, `actors.max`) as long as the batch keeps its
/// chunks ([`crate::config::ActorConfig::chunks`], compared on its own).
pub const RESUME_FREE: [&str; 5] = [
    "ppo.threads",
    "service.threads",
    "actors.count",
    "actors.max",
    "actors.chunks_per_iteration",
];

impl RunConfig {
    /// Whether `requested` may continue the run whose own config is `self`: the same in every
    /// field but `total_env_steps`, the thread and actor counts (which never change a result:
    /// [`RESUME_FREE`]; the batch's chunks must stay) and the dotted keys in `ignore`, with a
    /// budget no smaller.
    pub fn resume_mismatch(
        &self,
        requested: &RunConfig,
        ignore: &[&str],
    ) -> Option<ResumeMismatch> {
        let ignore: Vec<&str> = ignore
            .iter()
            .copied()
            .chain(["total_env_steps"])
            .chain(RESUME_FREE)
            .collect();
        if let Some(d) = self.first_difference(requested, &ignore) {
            return Some(ResumeMismatch::Field(d));
        }
        let (own_chunks, chunks) = (self.actors.chunks(), requested.actors.chunks());
        if own_chunks != chunks {
            return Some(ResumeMismatch::Field(FieldDifference {
                field: "actors.chunks_per_iteration".to_owned(),
                left: own_chunks.to_string(),
                right: chunks.to_string(),
            }));
        }
        (requested.total_env_steps < self.total_env_steps).then_some(ResumeMismatch::Shorter {
            own: self.total_env_steps,
            requested: requested.total_env_steps,
        })
    }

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

    #[test]
    fn a_resume_may_change_the_actors_but_not_the_batchs_chunks() {
        let own = RunConfig::preset("lava-2", Mode::Pegmarl);
        assert_eq!(own.actors.chunks(), 2);
        // Four actors collecting the same two chunks: the same run.
        let mut more = own.clone();
        more.actors.count = 4;
        more.actors.chunks_per_iteration = 2;
        assert_eq!(own.resume_mismatch(&more, &[]), None);
        more.actors.max = 8;
        assert_eq!(own.resume_mismatch(&more, &[]), None);
        // Four actors with the default chunk count would make the batch four chunks.
        more.actors.chunks_per_iteration = 0;
        let Some(ResumeMismatch::Field(d)) = own.resume_mismatch(&more, &[]) else {
            panic!("the batch changed")
        };
        assert_eq!(
            (d.field.as_str(), d.left.as_str(), d.right.as_str()),
            ("actors.chunks_per_iteration", "2", "4")
        );
    }

    #[test]
    fn a_resume_may_only_extend_the_budget() {
        let own = RunConfig::preset("lava-2", Mode::Pegmarl);
        let mut longer = own.clone();
        longer.total_env_steps *= 2;
        assert_eq!(own.resume_mismatch(&longer, &[]), None);
        assert_eq!(
            longer.resume_mismatch(&own, &[]),
            Some(ResumeMismatch::Shorter {
                own: longer.total_env_steps,
                requested: own.total_env_steps
            })
        );
        let mut other = longer.clone();
        other.seed += 1;
        assert!(matches!(
            own.resume_mismatch(&other, &[]),
            Some(ResumeMismatch::Field(d)) if d.field == "seed"
        ));
        assert_eq!(own.resume_mismatch(&other, &["seed"]), None);
        let mut threads = own.clone();
        threads.ppo.threads = 1;
        threads.service.threads = 3;
        assert_eq!(
            own.resume_mismatch(&threads, &[]),
            None,
            "threads change no result"
        );
    }
}
