#![allow(clippy::unwrap_used)]
use super::*;
use proptest::prelude::*;

fn scheduler() -> SemanticScheduler {
    SemanticScheduler::new(ScheduleConfig::default()).unwrap()
}

fn nominal() -> ScheduleInputs {
    ScheduleInputs {
        distance_to_anchor_m: Some(30.0),
        ..ScheduleInputs::default()
    }
}

/// Sends at 0 and closes the query at `reply`; returns the scheduler.
fn sent_at_zero(reply: Nanos) -> SemanticScheduler {
    let mut s = scheduler();
    assert!(s.due(0, &nominal()));
    s.on_sent(0).unwrap();
    s.on_reply_or_deadline(reply).unwrap();
    s
}

#[test]
fn defaults_are_the_paper_rates() {
    let c = ScheduleConfig::default();
    assert_eq!(c.nominal_period_s, 2.0, "0.5 Hz nominal");
    assert_eq!(c.elevated_period_s, 1.0, "1.0 Hz elevated");
    assert_eq!(c.near_target_m, 12.0);
}

#[test]
fn first_query_is_due_at_once() {
    assert!(scheduler().due(0, &nominal()));
    assert!(scheduler().due(-5, &nominal()));
}

#[test]
fn nominal_cadence_is_two_seconds_send_to_send() {
    let s = sent_at_zero(secs(0.5));
    assert!(!s.due(secs(1.999), &nominal()));
    assert!(s.due(secs(2.0), &nominal()));
    assert_eq!(s.cadence(&nominal()), Cadence::Nominal);
    assert_eq!(s.period_s(&nominal()), 2.0);
}

#[test]
fn near_target_is_strictly_below_twelve_metres() {
    let s = sent_at_zero(secs(0.5));
    let at = |d: f64| ScheduleInputs {
        distance_to_anchor_m: Some(d),
        ..ScheduleInputs::default()
    };
    assert_eq!(s.cadence(&at(11.99)), Cadence::NearTarget);
    assert!(s.due(secs(1.0), &at(11.99)));
    assert!(!s.due(secs(0.999), &at(11.99)));
    assert_eq!(s.cadence(&at(12.0)), Cadence::Nominal);
    assert!(!s.due(secs(1.0), &at(12.0)));
    assert_eq!(s.cadence(&at(f64::NAN)), Cadence::Nominal);
    assert_eq!(s.cadence(&ScheduleInputs::default()), Cadence::Nominal);
}

#[test]
fn depth_uncertainty_elevates() {
    let s = sent_at_zero(secs(0.5));
    let i = ScheduleInputs {
        high_depth_uncertainty: true,
        ..nominal()
    };
    assert_eq!(s.cadence(&i), Cadence::DepthUncertainty);
    assert!(s.due(secs(1.0), &i));
    assert!(!s.due(secs(1.0), &nominal()));
}

#[test]
fn repeated_object_elevates() {
    let s = sent_at_zero(secs(0.5));
    let i = ScheduleInputs {
        repeated_object: true,
        ..nominal()
    };
    assert_eq!(s.cadence(&i), Cadence::RepeatedObject);
    assert!(s.due(secs(1.0), &i));
}

#[test]
fn regrounding_is_immediate_but_floored_at_the_elevated_period() {
    let i = ScheduleInputs {
        regrounding_requested: true,
        ..nominal()
    };
    // Reply (say, a tentative update) 0.3 s after sending: not yet.
    let s = sent_at_zero(secs(0.3));
    assert_eq!(s.cadence(&i), Cadence::Regrounding);
    assert!(!s.due(secs(0.3), &i));
    assert!(!s.due(secs(0.999), &i));
    assert!(s.due(secs(1.0), &i));
    // Reply after 1.4 s: due right away.
    let s = sent_at_zero(secs(1.4));
    assert!(s.due(secs(1.4), &i));
    assert!(!s.due(secs(1.4), &nominal()));
}

#[test]
fn one_query_in_flight_at_most() {
    let mut s = scheduler();
    s.on_sent(0).unwrap();
    assert!(s.in_flight());
    assert!(!s.due(secs(10.0), &nominal()), "in flight is never due");
    assert_eq!(s.next_due_at(&nominal()), None);
    assert_eq!(
        s.on_sent(secs(5.0)),
        Err(ScheduleError::QueryInFlight { since: 0 })
    );
    s.on_reply_or_deadline(secs(5.0)).unwrap();
    assert!(s.due(secs(5.0), &nominal()));
    assert_eq!(
        s.on_reply_or_deadline(secs(5.0)),
        Err(ScheduleError::NoQueryInFlight)
    );
}

#[test]
fn sending_faster_than_the_elevated_period_is_refused() {
    let mut s = sent_at_zero(secs(0.1));
    let before = s.clone();
    assert_eq!(
        s.on_sent(secs(0.5)),
        Err(ScheduleError::TooSoon {
            since_last_nanos: secs(0.5),
            min_nanos: secs(1.0)
        })
    );
    assert_eq!(s, before);
    s.on_sent(secs(1.0)).unwrap();
}

#[test]
fn time_going_backwards_is_refused_and_changes_nothing() {
    let mut s = sent_at_zero(secs(3.0));
    let before = s.clone();
    assert!(!s.due(secs(2.5), &nominal()));
    assert_eq!(
        s.on_sent(secs(2.5)),
        Err(ScheduleError::TimeWentBackwards {
            now: secs(2.5),
            last: secs(3.0)
        })
    );
    assert_eq!(s, before);
    s.on_sent(secs(3.0)).unwrap();
    let before = s.clone();
    assert!(matches!(
        s.on_reply_or_deadline(secs(2.0)),
        Err(ScheduleError::TimeWentBackwards { .. })
    ));
    assert_eq!(s, before);
}

#[test]
fn bad_configs_are_refused() {
    let bad = [
        (
            ScheduleConfig {
                nominal_period_s: 0.0,
                ..ScheduleConfig::default()
            },
            "nominal_period_s",
        ),
        (
            ScheduleConfig {
                elevated_period_s: f64::NAN,
                ..ScheduleConfig::default()
            },
            "elevated_period_s",
        ),
        (
            ScheduleConfig {
                elevated_period_s: 3.0,
                ..ScheduleConfig::default()
            },
            "elevated_period_s",
        ),
        (
            ScheduleConfig {
                near_target_m: -1.0,
                ..ScheduleConfig::default()
            },
            "near_target_m",
        ),
    ];
    for (config, field) in bad {
        let err = SemanticScheduler::new(config).unwrap_err();
        assert_eq!(err.field(), Some(field), "{err}");
    }
}

#[test]
fn config_reads_from_partial_file_and_refuses_unknown_fields() {
    use serde::de::value::{Error, MapDeserializer};
    use serde::Deserialize;
    let partial = MapDeserializer::<_, Error>::new([("near_target_m", 8.0)].into_iter());
    let c = ScheduleConfig::deserialize(partial).unwrap();
    assert_eq!(c.near_target_m, 8.0);
    assert_eq!(c.nominal_period_s, 2.0);
    let unknown = MapDeserializer::<_, Error>::new([("rate_hz", 1.0)].into_iter());
    assert!(ScheduleConfig::deserialize(unknown).is_err());
}

proptest! {
    /// Driving the scheduler as an adapter would, queries are never
    /// closer than the elevated period and never overlap.
    #[test]
    fn never_faster_than_elevated_and_never_two_in_flight(
        steps in proptest::collection::vec((0i64..400, any::<bool>(), any::<u8>()), 1..300)
    ) {
        let mut s = scheduler();
        let mut now: Nanos = 0;
        let mut sends: Vec<Nanos> = Vec::new();
        for (dt_ms, reply, flags) in steps {
            now += dt_ms * 1_000_000;
            let inputs = ScheduleInputs {
                distance_to_anchor_m: Some(f64::from(flags % 40)),
                high_depth_uncertainty: flags & 0x40 != 0,
                repeated_object: flags & 0x80 != 0,
                regrounding_requested: flags & 0x20 != 0,
            };
            if s.due(now, &inputs) {
                prop_assert!(!s.in_flight());
                prop_assert!(s.on_sent(now).is_ok());
                sends.push(now);
            } else if s.in_flight() && reply {
                prop_assert!(s.on_reply_or_deadline(now).is_ok());
            }
        }
        for pair in sends.windows(2) {
            prop_assert!(pair[1] - pair[0] >= secs(1.0));
        }
    }
}
