//! Property tests (proptest, with shrinking) on the REST query parsers: any query
//! string is parsed or refused, any parsed values are checked or refused naming
//! a field, never a panic or an overflow; what passes is in range.

use axum::extract::Query;
use proptest::prelude::*;
use repoint_twin::rest::{AlarmsQuery, HistoryQuery, ThrowsQuery, limit_of};
use repoint_twin_core::Channel;

const NOW: i64 = 1_765_000_000_000_000_000;

fn uri(query: &str) -> axum::http::Uri {
    format!("/h?{query}")
        .parse()
        .unwrap_or_else(|_| "/h".parse().expect("a plain path parses"))
}

/// Query strings near the real ones: known and unknown names, numbers of any size.
fn query_string() -> impl Strategy<Value = String> {
    let name = prop_oneof![
        Just("quantity".to_string()),
        Just("bearer".to_string()),
        Just("from_ns".to_string()),
        Just("to_ns".to_string()),
        Just("points".to_string()),
        Just("format".to_string()),
        Just("limit".to_string()),
        Just("open".to_string()),
        "[a-z_]{1,8}",
    ];
    let value = prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        any::<u64>().prop_map(|v| v.to_string()),
        Just("current_a".to_string()),
        Just("csv".to_string()),
        Just("true".to_string()),
        "[ -~]{0,12}".prop_map(|s| s.replace(['&', '#'], "")),
        "%[0-9A-F]{2}",
    ];
    prop::collection::vec((name, value), 0..8).prop_map(|kv| {
        kv.into_iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join("&")
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_query_string_is_parsed_and_checked_or_refused_by_name(q in query_string()) {
        let u = uri(&q);
        if let Ok(Query(h)) = Query::<HistoryQuery>::try_from_uri(&u) {
            match h.check(NOW) {
                Ok(r) => {
                    prop_assert!(0 <= r.from_ns && r.from_ns < r.to_ns);
                    prop_assert!((1..=10_000).contains(&r.points));
                    prop_assert!(Channel::ALL.contains(&r.channel));
                }
                Err(e) => prop_assert!(
                    ["quantity", "bearer", "from_ns", "to_ns", "points", "format"].contains(&e.field),
                    "{e:?}"
                ),
            }
        }
        if let Ok(Query(t)) = Query::<ThrowsQuery>::try_from_uri(&u)
            && let Ok(l) = limit_of(t.limit, 50, 1000)
        {
            prop_assert!((1..=1000).contains(&l));
        }
        if let Ok(Query(a)) = Query::<AlarmsQuery>::try_from_uri(&u)
            && let Ok(l) = limit_of(a.limit, 200, 1000)
        {
            prop_assert!((1..=1000).contains(&l));
        }
    }

    #[test]
    fn any_range_is_checked_without_overflow(
        from in prop::option::of(any::<i64>()),
        to in prop::option::of(any::<i64>()),
        points in prop::option::of(any::<i64>()),
        bearer in any::<u8>(),
        now in any::<i64>(),
    ) {
        let q = HistoryQuery {
            quantity: "current_a".into(),
            bearer,
            from_ns: from,
            to_ns: to,
            points,
            format: None,
        };
        let r = q.check(now);
        let in_range = from.is_none_or(|f| f >= 0)
            && to.is_none_or(|t| t >= 0)
            && (1..=16).contains(&bearer)
            && points.is_none_or(|p| (1..=10_000).contains(&p));
        if !in_range {
            prop_assert!(r.is_err());
        }
        if let (Some(f), Some(t)) = (from, to) {
            prop_assert_eq!(r.is_ok(), in_range && f < t);
        }
    }
}
