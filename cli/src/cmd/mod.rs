//! One module per `pegmarl` subcommand.

pub mod bench;
pub mod config;
pub mod demos;
pub mod env;
pub mod eval;
pub mod eval_experts;
pub mod inspect;
pub mod plot;
pub mod render;
pub mod tls;
pub mod train;

use pegmarl_core::config::shorten;

/// An episode count (`--episodes` or its default) capped by `PEGMARL_MAX_EPISODES`
/// ([`shorten`]: the documented way to shorten a command for checks); logged when shortened.
pub(crate) fn shortened_episodes<T>(n: T, what: &str) -> anyhow::Result<T>
where
    T: TryInto<u64> + TryFrom<u64> + Copy,
{
    let Ok(wide) = n.try_into() else {
        return Ok(n);
    };
    let capped = shorten::capped(shorten::MAX_EPISODES_VAR, what, wide)?;
    Ok(T::try_from(capped).unwrap_or(n))
}
