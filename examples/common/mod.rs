//! Networks shared by the network benchmarks (`network_scaling`, `network_scp`,
//! `network_bound`).

use lcv::model::{Belt, Economics, InfeedMode, Station};
use lcv::network::{Edge, Energy, NetBelt, NetModel, Source};

/// A chain of `belts` belts of 100 volumes and 4 materials, two stations each: belt `b`'s
/// discharge feeds belt `b+1` (90 %, 2 steps), and the last belt's discharge returns 30 %
/// to the first (10 steps), so the recirculation and the delays are exercised.
pub fn chain(belts: usize) -> NetModel {
    let m = 100;
    let nb: Vec<NetBelt> = (0..belts)
        .map(|b| NetBelt {
            name: format!("belt-{b}"),
            belt: Belt {
                volumes: m,
                stations: vec![
                    Station { name: "s0".into(), material: b % 4, first: 20, end: 24, capacity: 1.0 },
                    Station { name: "s1".into(), material: (b + 1) % 4, first: 60, end: 64, capacity: 0.8 },
                ],
                infeed_mode: InfeedMode::Metered,
                r_min: 0.4,
                r_max: 1.2,
                u_min: -0.04,
                u_max: 0.04,
            },
            dx_m: 0.5,
            r_initial: 0.7,
            energy: Energy { kw_idle: 0.4, kw_per_m_s: 2.4, kw_per_m_s2: 0.0 },
        })
        .collect();
    let mut edges: Vec<Edge> =
        (0..belts.saturating_sub(1)).map(|b| Edge { source: Source::Discharge(b), to: b + 1, fraction: vec![0.9; 4], delay: 2 }).collect();
    if belts > 1 {
        edges.push(Edge { source: Source::Discharge(belts - 1), to: 0, fraction: vec![0.3; 4], delay: 10 });
    }
    NetModel::new(
        (0..4).map(|i| format!("m{i}")).collect(),
        nb,
        edges,
        vec![],
        Economics { price: vec![0.02, 0.01, 0.03, 0.015], opportunity_cost: vec![0.02, 0.01, 0.03, 0.015], tipping_fee: 0.0 },
        1.0,
        0.08,
        0.0,
        (0..belts).collect(),
    )
}
