//! The drone-swarm plant: each potential field alone, the thresholds, safety, and the
//! environment through MuJoCo.

// Helpers here are test code too: a panic is the failure report.
#![allow(clippy::unwrap_used)]

use auc_dm_assets::{Obstacle, SwarmLayout};
use auc_sim::swarm::{FieldGains, Plant, SwarmConfig, SwarmEnv, SwarmPdps, pdp, pdp_specs};
use auc_sim::{Env, SimError};

fn only(field: &str) -> FieldGains {
    let all = FieldGains::default();
    FieldGains {
        goal: if field == "goal" { all.goal } else { 0.0 },
        obstacle: if field == "obstacle" {
            all.obstacle
        } else {
            0.0
        },
        centroid_attraction: if field == "attraction" {
            all.centroid_attraction
        } else {
            0.0
        },
        centroid_repulsion: if field == "repulsion" {
            all.centroid_repulsion
        } else {
            0.0
        },
        ..all
    }
}

fn pdps(t_ca: f64, t_cr: f64, t_or: f64, cluster: usize) -> SwarmPdps {
    SwarmPdps {
        attractive_centroid: t_ca,
        repulsive_centroid: t_cr,
        repulsive_obstacle: t_or,
        cluster_size: cluster,
    }
}

fn layout(n: usize, obstacles: Vec<Obstacle>) -> SwarmLayout {
    SwarmLayout {
        n_drones: n,
        obstacles,
        ..SwarmLayout::default()
    }
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

// ---- the fields, one at a time, on the plant function ----

#[test]
fn goal_attraction_points_at_the_goal() {
    let layout = layout(1, vec![]);
    let gains = only("goal");
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    let p = [-3.0, 2.0];
    let v = sut.behaviours(&[p], 0, &pdps(1.0, 0.5, 1.0, 1)).total();
    let to_goal = [layout.goal[0] - p[0], layout.goal[1] - p[1]];
    let cos = dot(v, to_goal) / (dot(v, v).sqrt() * dot(to_goal, to_goal).sqrt());
    assert!((cos - 1.0).abs() < 1e-12, "cos = {cos}");
}

#[test]
fn obstacle_repulsion_pushes_outwards_only_within_the_repulsive_obstacle_threshold() {
    let obstacle = Obstacle {
        x: 0.0,
        y: 0.0,
        radius: 0.5,
    };
    let layout = layout(1, vec![obstacle]);
    let gains = only("obstacle");
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    // Clearance 0.6 from the surface, on the +x side.
    let p = [0.5 + layout.drone_radius + 0.6, 0.0];
    let inside = sut.behaviours(&[p], 0, &pdps(1.0, 0.5, 1.0, 1)).obstacle;
    assert!(inside[0] > 0.0 && inside[1].abs() < 1e-12, "{inside:?}");
    let outside = sut.behaviours(&[p], 0, &pdps(1.0, 0.5, 0.5, 1)).obstacle;
    assert_eq!(outside, [0.0, 0.0]);
}

#[test]
fn obstacle_repulsion_grows_as_the_drone_nears_the_obstacle_and_with_the_threshold() {
    let layout = layout(
        1,
        vec![Obstacle {
            x: 0.0,
            y: 0.0,
            radius: 0.5,
        }],
    );
    let gains = only("obstacle");
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    let push = |clearance: f64, t_or: f64| {
        let p = [0.5 + layout.drone_radius + clearance, 0.0];
        sut.behaviours(&[p], 0, &pdps(1.0, 0.5, t_or, 1)).obstacle[0]
    };
    assert!(push(0.2, 1.0) > push(0.6, 1.0));
    assert!(push(0.6, 2.0) > push(0.6, 1.0));
}

#[test]
fn centroid_attraction_acts_only_beyond_the_attractive_centroid_threshold() {
    let layout = layout(2, vec![]);
    let gains = only("attraction");
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    // Each drone is 1.0 from the centroid of their two-drone cluster.
    let positions = [[-1.0, 0.0], [1.0, 0.0]];
    let pulled = sut
        .behaviours(&positions, 0, &pdps(0.8, 0.1, 1.0, 2))
        .centroid_attraction;
    assert!(
        pulled[0] > 0.0,
        "the left drone is pulled right, towards the centroid: {pulled:?}"
    );
    let free = sut
        .behaviours(&positions, 0, &pdps(1.2, 0.1, 1.0, 2))
        .centroid_attraction;
    assert_eq!(free, [0.0, 0.0]);
}

#[test]
fn centroid_repulsion_acts_only_within_the_repulsive_centroid_threshold() {
    let layout = layout(2, vec![]);
    let gains = only("repulsion");
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    // The two drones are 0.6 apart, each 0.3 from their centre.
    let positions = [[-0.3, 0.0], [0.3, 0.0]];
    let pushed = sut
        .behaviours(&positions, 0, &pdps(4.0, 0.8, 1.0, 2))
        .centroid_repulsion;
    assert!(
        pushed[0] < 0.0 && pushed[1] == 0.0,
        "the left drone is pushed left: {pushed:?}"
    );
    let free = sut
        .behaviours(&positions, 0, &pdps(4.0, 0.5, 1.0, 2))
        .centroid_repulsion;
    assert_eq!(free, [0.0, 0.0]);
}

#[test]
fn centroid_repulsion_ignores_drones_outside_the_local_cluster() {
    let layout = layout(3, vec![]);
    let gains = only("repulsion");
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    // Drone 0's nearest neighbour is drone 1; with a local cluster of 2, drone 2 is not in it.
    let positions = [[0.0, 0.0], [0.0, 0.4], [0.5, 0.0]];
    let pushed = sut
        .behaviours(&positions, 0, &pdps(4.0, 0.8, 1.0, 2))
        .centroid_repulsion;
    assert!(
        pushed[0] == 0.0 && pushed[1] < 0.0,
        "pushed away from drone 1 only: {pushed:?}"
    );
}

#[test]
fn a_local_cluster_is_the_drone_and_its_nearest_neighbours() {
    let layout = layout(5, vec![]);
    let gains = FieldGains::default();
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    let positions = [[0.0, 0.0], [5.0, 0.0], [1.0, 0.0], [0.0, 2.0], [-3.0, 0.0]];
    assert_eq!(sut.local_cluster(&positions, 0, 3), vec![0, 2, 3]);
    assert_eq!(sut.local_cluster(&positions, 1, 2), vec![1, 2]);
    assert_eq!(sut.local_cluster(&positions, 4, 1), vec![4]);
    assert_eq!(
        sut.local_cluster(&positions, 3, 9),
        vec![0, 1, 2, 3, 4],
        "capped at the swarm"
    );
}

#[test]
fn a_drone_alone_in_its_local_cluster_feels_no_centroid_fields() {
    let layout = layout(3, vec![]);
    let gains = FieldGains::default();
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    let positions = [[0.0, 0.0], [3.0, 0.0], [6.0, 0.0]];
    let b = sut.behaviours(&positions, 1, &pdps(0.2, 2.0, 1.0, 1));
    assert_eq!(b.centroid_attraction, [0.0, 0.0]);
    assert_eq!(b.centroid_repulsion, [0.0, 0.0]);
}

#[test]
fn commanded_speed_never_exceeds_the_actuator_limit() {
    let layout = layout(
        2,
        vec![Obstacle {
            x: 0.0,
            y: 0.0,
            radius: 0.5,
        }],
    );
    let gains = FieldGains {
        goal: 100.0,
        goal_speed: 100.0,
        ..FieldGains::default()
    };
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    for v in sut.commanded_velocities(&[[0.7, 0.0], [-6.0, 4.0]], &pdps(1.0, 0.5, 3.0, 2)) {
        assert!(v[0].hypot(v[1]) <= layout.max_speed + 1e-12, "{v:?}");
    }
}

#[test]
fn safety_metrics_report_clearances_and_count_collisions() {
    let layout = layout(
        3,
        vec![Obstacle {
            x: 5.0,
            y: 0.0,
            radius: 1.0,
        }],
    );
    let gains = FieldGains::default();
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    let r = layout.drone_radius;
    // Drones 0 and 1 overlap; drone 2 touches into the obstacle.
    let metrics = sut.safety(&[[0.0, 0.0], [0.2, 0.0], [5.0 - 1.0 - r + 0.05, 0.0]]);
    assert_eq!(metrics.collisions, 2);
    assert!((metrics.min_agent_distance - (0.2 - 2.0 * r)).abs() < 1e-12);
    assert!((metrics.min_obstacle_distance + 0.05).abs() < 1e-12);
}

// ---- through MuJoCo ----

fn env(layout: SwarmLayout, gains: FieldGains) -> SwarmEnv {
    SwarmEnv::new(SwarmConfig {
        layout,
        gains,
        start_jitter: 0.0,
        ..SwarmConfig::default()
    })
    .expect("the swarm model builds")
}

fn run(env: &mut SwarmEnv, action: &[f64], steps: usize) -> Vec<auc_sim::Step> {
    (0..steps)
        .map(|_| env.step(action).expect("a valid step"))
        .collect()
}

#[test]
fn under_goal_attraction_alone_a_drone_flies_to_the_goal_at_constant_altitude() {
    let mut sut = env(layout(1, vec![]), only("goal"));
    sut.reset(0).unwrap();
    let goal = sut.config().layout.goal;
    let start = distance(sut.positions()[0], goal);
    let steps = run(&mut sut, &[1.0, 0.5, 1.0, 1.0], 100);
    let end = distance(sut.positions()[0], goal);
    assert!(end < start - 4.0, "from {start} to {end}");
    assert!(
        steps.iter().all(|s| s.reward > 0.0),
        "every step makes progress"
    );
    let z = sut.physics().data().xpos()[1][2];
    assert!(
        (z - sut.config().layout.altitude).abs() < 1e-3,
        "altitude held: {z}"
    );
}

#[test]
fn under_obstacle_repulsion_alone_a_drone_retreats_to_the_threshold() {
    let obstacle = Obstacle {
        x: -7.0,
        y: 0.0,
        radius: 0.5,
    };
    let mut layout = layout(1, vec![obstacle]);
    layout.start = [-7.0 + 0.5 + layout.drone_radius + 0.2, 0.0];
    let mut sut = env(layout, only("obstacle"));
    sut.reset(0).unwrap();
    let t_or = 1.0;
    let steps = run(&mut sut, &[1.0, 0.5, t_or, 1.0], 200);
    let clearance = steps.last().unwrap().safety.min_obstacle_distance;
    assert!(
        clearance > 0.2 + 0.3,
        "it moved away: clearance {clearance}"
    );
    assert!(
        clearance < t_or + 0.05,
        "and stopped near T_OR = {t_or}: clearance {clearance}"
    );
}

#[test]
fn under_centroid_attraction_alone_a_subcluster_gathers_to_the_threshold() {
    let mut layout = layout(4, vec![]);
    layout.start_spacing = 4.0;
    let mut sut = env(layout, only("attraction"));
    sut.reset(0).unwrap();
    let t_ca = 1.0;
    run(&mut sut, &[t_ca, 0.1, 1.0, 4.0], 300);
    let p = sut.positions();
    let centroid = [
        p.iter().map(|q| q[0]).sum::<f64>() / 4.0,
        p.iter().map(|q| q[1]).sum::<f64>() / 4.0,
    ];
    for q in p {
        let r = distance(*q, centroid);
        assert!(r < t_ca + 0.05, "within T_CA of the centroid: {r}");
        assert!(r > t_ca - 0.3, "but not collapsed onto it: {r}");
    }
}

#[test]
fn under_centroid_repulsion_alone_a_subcluster_spreads_to_the_threshold() {
    let mut layout = layout(4, vec![]);
    layout.start_spacing = 0.4;
    let mut sut = env(layout, only("repulsion"));
    sut.reset(0).unwrap();
    let t_cr = 1.2;
    run(&mut sut, &[4.0, t_cr, 1.0, 4.0], 300);
    let p = sut.positions();
    for (i, a) in p.iter().enumerate() {
        let nearest = p
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, b)| distance(*a, *b))
            .fold(f64::INFINITY, f64::min);
        assert!(nearest > t_cr - 0.1, "pushed apart to T_CR: {nearest}");
        assert!(nearest < t_cr + 0.05, "and no further: {nearest}");
    }
}

fn closest_obstacle_approach(t_or: f64) -> f64 {
    let mut sut = SwarmEnv::new(SwarmConfig::default()).unwrap();
    sut.reset(3).unwrap();
    let mut action: Vec<f64> = pdp_specs(sut.config().layout.n_drones)
        .iter()
        .map(|p| p.default)
        .collect();
    action[pdp::REPULSIVE_OBSTACLE] = t_or;
    let mut closest = f64::INFINITY;
    for _ in 0..sut.spec().episode_steps {
        let step = sut.step(&action).unwrap();
        closest = closest.min(step.safety.min_obstacle_distance);
        if step.done {
            break;
        }
    }
    closest
}

#[test]
fn a_larger_repulsive_obstacle_threshold_keeps_the_swarm_farther_from_obstacles() {
    let near = closest_obstacle_approach(0.2);
    let far = closest_obstacle_approach(1.5);
    assert!(
        far > near + 0.2,
        "T_OR = 1.5 came within {far} m, T_OR = 0.2 within {near} m"
    );
}

#[test]
fn with_default_pdps_the_swarm_reaches_the_goal_before_the_episode_ends() {
    let mut sut = SwarmEnv::new(SwarmConfig::default()).unwrap();
    sut.reset(1).unwrap();
    let action: Vec<f64> = sut.spec().pdps.iter().map(|p| p.default).collect();
    let mut steps = 0;
    loop {
        steps += 1;
        if sut.step(&action).unwrap().done {
            break;
        }
    }
    assert!(
        steps < sut.spec().episode_steps,
        "arrived after {steps} steps"
    );
}

#[test]
fn the_same_seed_gives_the_same_trajectory_bit_for_bit() {
    let trajectory = |seed| {
        let mut sut = SwarmEnv::new(SwarmConfig::default()).unwrap();
        sut.reset(seed).unwrap();
        let action: Vec<f64> = sut.spec().pdps.iter().map(|p| p.default).collect();
        run(&mut sut, &action, 50)
            .into_iter()
            .flat_map(|s| s.observation)
            .map(f64::to_bits)
            .collect::<Vec<_>>()
    };
    assert_eq!(trajectory(5), trajectory(5));
    assert_ne!(trajectory(5), trajectory(6));
}

#[test]
fn bad_pdp_vectors_are_refused_by_name_and_change_nothing() {
    let mut sut = SwarmEnv::new(SwarmConfig::default()).unwrap();
    sut.reset(0).unwrap();
    let before = sut.integration_state();
    let good: Vec<f64> = sut.spec().pdps.iter().map(|p| p.default).collect();

    let mut nan = good.clone();
    nan[1] = f64::NAN;
    assert!(matches!(
        sut.step(&nan),
        Err(SimError::NotFinite { index: 1, .. })
    ));
    let mut too_big = good.clone();
    too_big[pdp::REPULSIVE_OBSTACLE] = 30.0;
    let message = sut.step(&too_big).unwrap_err().to_string();
    assert!(
        message.contains("repulsive obstacle threshold") && message.contains("30"),
        "{message}"
    );
    assert!(matches!(
        sut.step(&good[..3]),
        Err(SimError::LengthMismatch {
            expected: 4,
            got: 3,
            ..
        })
    ));
    assert_eq!(
        sut.integration_state(),
        before,
        "refused actions leave the state as it was"
    );
    sut.step(&good).expect("a good action still steps");
}

#[test]
fn the_local_cluster_size_is_applied_as_an_integer() {
    let specs = pdp_specs(12);
    let sut = SwarmPdps::from_vector(&[1.0, 0.5, 1.0, 3.6], &specs).unwrap();
    assert_eq!(sut.cluster_size, 4);
    assert_eq!(sut.to_vector()[pdp::CLUSTER_SIZE], 4.0);
}

#[test]
fn stepping_before_reset_is_refused() {
    let mut sut = SwarmEnv::new(SwarmConfig::default()).unwrap();
    assert!(matches!(
        sut.step(&[1.0, 0.5, 1.0, 4.0]),
        Err(SimError::NotRunning(_))
    ));
}

#[test]
fn the_measured_pdps_are_the_geometry_each_threshold_sets() {
    let obstacle = Obstacle {
        x: 10.0,
        y: 0.0,
        radius: 0.5,
    };
    let layout = layout(3, vec![obstacle]);
    let gains = FieldGains::default();
    let sut = Plant {
        layout: &layout,
        gains: &gains,
    };
    // Three drones on a line, 1 m and 2 m apart; the last 1 m from the obstacle's surface.
    let r = layout.drone_radius;
    let x2 = 10.0 - 0.5 - r - 1.0;
    let positions = [[x2 - 3.0, 0.0], [x2 - 2.0, 0.0], [x2, 0.0]];
    let [to_centroid, spacing, clearance, cluster] =
        sut.geometry(&positions, &pdps(1.0, 0.5, 1.0, 2));
    // Pairs as local clusters: {0,1}, {1,0}, {2,1}; centroid distances 0.5, 0.5, 1.
    assert!((to_centroid - 2.0 / 3.0).abs() < 1e-12, "{to_centroid}");
    assert!((spacing - 4.0 / 3.0).abs() < 1e-12, "{spacing}");
    assert!((clearance - 1.0).abs() < 1e-12, "{clearance}");
    assert_eq!(cluster, 2.0);
    // A single-drone cluster has no centroid distance; the spacing is to the nearest drone.
    let [to_centroid, spacing, ..] = sut.geometry(&positions, &pdps(1.0, 0.5, 1.0, 1));
    assert_eq!(to_centroid, 0.0);
    assert!((spacing - 4.0 / 3.0).abs() < 1e-12);
}
