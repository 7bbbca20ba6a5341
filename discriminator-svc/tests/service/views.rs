//! The state view of a set (`personal` or `observation`, from its manifest): the service checks
//! it against the scenario's dims and `discriminator.view`, and reports it in `Info`.

use crate::support::settings;
use pegmarl_core::config::StateViewSetting;
use pegmarl_core::demo::{AgentDemos, DemoSet, DemoView};
use pegmarl_discriminator::{Discriminator, ServiceError};

/// A lava-2 set of `dim`-number states in `view` (one two-row episode per agent).
fn set(view: DemoView, dim: usize) -> DemoSet {
    let agents = (0..2)
        .map(|i| {
            let mut a = AgentDemos::new("lava-2", i, dim, 5, "test");
            a.view = view;
            a.push_step(&vec![0.0; dim], 1, &vec![0.5; dim], 0.0, false);
            a.push_step(&vec![0.5; dim], 1, &vec![1.0; dim], 1.0, true);
            a
        })
        .collect();
    DemoSet {
        scenario: "lava-2".into(),
        source: "test".into(),
        agents,
    }
}

fn refusal(setting: StateViewSetting, set: DemoSet) -> String {
    let mut s = settings();
    s.discriminator.view = setting;
    s.discriminator.goal_hold_steps = 0;
    let err = Discriminator::new(s, set).unwrap_err();
    assert!(matches!(err, ServiceError::Mismatch(_)), "{err}");
    err.to_string()
}

#[test]
fn a_set_of_the_view_the_config_does_not_take_is_refused_naming_both() {
    // lava-2: personal states have 2 numbers, observations 4 (both agents' positions).
    let joint = refusal(StateViewSetting::Personal, set(DemoView::Observation, 4));
    assert!(
        joint.contains("`observation` view (a joint set)")
            && joint.contains("discriminator.view = \"personal\""),
        "{joint}"
    );
    let personal = refusal(StateViewSetting::Observation, set(DemoView::Personal, 2));
    assert!(
        personal.contains("`personal` view (a personalized set)")
            && personal.contains("load a joint set"),
        "{personal}"
    );
    // `auto` and the matching setting take either.
    for (setting, view, dim) in [
        (StateViewSetting::Auto, DemoView::Observation, 4),
        (StateViewSetting::Observation, DemoView::Observation, 4),
        (StateViewSetting::Auto, DemoView::Personal, 2),
        (StateViewSetting::Personal, DemoView::Personal, 2),
    ] {
        let mut s = settings();
        s.discriminator.view = setting;
        s.discriminator.goal_hold_steps = 0;
        Discriminator::new(s, set(view, dim)).unwrap();
    }
}

#[test]
fn states_of_another_length_than_the_views_are_refused() {
    // An "observation" set with personal-length states, and the other way round.
    for (view, dim, expected) in [(DemoView::Observation, 2, 4), (DemoView::Personal, 4, 2)] {
        let err = refusal(StateViewSetting::Auto, set(view, dim));
        assert!(
            err.contains(&format!("{} states of {dim} dims", view.as_str()))
                && err.contains(&format!("the scenario has {expected}")),
            "{err}"
        );
    }
}
