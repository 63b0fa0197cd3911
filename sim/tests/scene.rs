//! What a viewer draws each domain from: the visible parts once, the moving ones' poses every
//! step — the robot's bodies for a DMC task (followed by the camera), the drones among the
//! swarm's obstacles and goal (seen whole).

#![allow(clippy::unwrap_used)]

use auc_dm_assets::Layout;
use auc_ipc::message::MAX_GEOMS;
use auc_sim::scene::{Moving, Scene, Shape};
use auc_sim::swarm::SwarmConfig;
use auc_sim::{Domain, make_env};

#[test]
fn every_domain_has_a_scene_whose_moving_parts_move_when_the_plant_steps() {
    for domain in Domain::ALL {
        let swarm = SwarmConfig::default();
        let mut env = make_env(domain, &Layout::from_env(), &swarm).unwrap();
        env.reset(3).unwrap();
        let scene = Scene::of(domain.name(), env.physics());
        let moving = Moving::of(env.physics().model());
        let name = domain.name();
        assert!(
            !moving.is_empty() && moving.len() <= MAX_GEOMS,
            "{name}: {}",
            moving.len()
        );
        // Every moving geom is drawn, each once, in its slot; static parts have none.
        let mut slots: Vec<usize> = scene.parts.iter().filter_map(|p| p.moving).collect();
        slots.sort_unstable();
        assert_eq!(slots, (0..moving.len()).collect::<Vec<_>>(), "{name}");
        assert!(
            scene.parts.iter().any(|p| p.shape == Shape::Plane),
            "{name}: no floor"
        );
        for p in &scene.parts {
            let norm: f64 = p.orientation.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-9, "{name} {}: {norm}", p.name);
            assert!(p.rgba.iter().all(|c| (0.0..=1.0).contains(c)), "{name}");
        }
        if domain.is_swarm() {
            assert_eq!(scene.follow, None, "the arena is seen whole");
            assert_eq!(moving.len(), swarm.layout.n_drones);
            assert!(scene.parts.iter().any(|p| p.name == "goal"));
            let obstacles = scene
                .parts
                .iter()
                .filter(|p| p.name.starts_with("obstacle_"));
            assert_eq!(obstacles.count(), swarm.layout.obstacles.len());
        } else {
            assert_eq!(scene.follow, Some(0), "{name}: one robot, followed");
        }
        let (before, q) = moving.poses(env.physics());
        assert_eq!((before.len(), q.len()), (moving.len(), moving.len()));
        // The first pose is the scene's.
        for p in scene.parts.iter().filter(|p| p.moving.is_some()) {
            let i = p.moving.unwrap();
            for (b, s) in before[i].iter().zip(p.position) {
                assert!((f64::from(*b) - s).abs() < 1e-5, "{name}");
            }
        }
        let action: Vec<f64> = env
            .spec()
            .action_bounds
            .iter()
            .map(|(low, high)| low + 0.9 * (high - low))
            .collect();
        for _ in 0..20 {
            env.step(&action).unwrap();
        }
        let (after, _) = moving.poses(env.physics());
        assert!(
            before.iter().zip(&after).any(|(a, b)| a != b),
            "{name}: nothing moved"
        );
    }
}
