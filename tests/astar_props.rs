//! Property tests of A* on random maps: its length equals the Dijkstra distance, the returned
//! path is legal (no blocked cell, no cut corner), and its cost equals the reported length.

use gridnav::map::{Grid, Move, Pos, NUM_ACTIONS};
use gridnav::plan::{distance_field, octile, path_length, AStar};
use rand::{RngExt, SeedableRng};

fn random_grid(rng: &mut rand::rngs::StdRng, w: usize, h: usize, p: f64) -> Grid {
    Grid::from_blocked(w, h, (0..w * h).map(|_| rng.random::<f64>() < p).collect())
}

#[test]
fn astar_equals_dijkstra_and_paths_are_legal() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(42);
    let mut astar = AStar::new();
    let (mut reachable, mut unreachable) = (0, 0);
    for trial in 0..300 {
        let (w, h) = (rng.random_range(1..40), rng.random_range(1..40));
        let p = [0.0, 0.1, 0.25, 0.4][trial % 4];
        let cc = trial % 5 == 0;
        let grid = random_grid(&mut rng, w, h, p);
        let free: Vec<Pos> = (0..grid.len()).map(|i| grid.pos(i)).filter(|c| grid.is_free(*c)).collect();
        if free.is_empty() {
            continue;
        }
        let goal = free[rng.random_range(0..free.len())];
        let dist = distance_field(&grid, goal, cc);
        for _ in 0..5 {
            let start = free[rng.random_range(0..free.len())];
            let r = astar.search(&grid, start, goal, cc);
            let d = dist[grid.index(start)];
            match (&r.path, r.length) {
                (Some(path), Some(len)) => {
                    reachable += 1;
                    assert!((len - d).abs() < 1e-9, "trial {trial}: A* {len} vs Dijkstra {d}");
                    assert!((path_length(path) - len).abs() < 1e-9);
                    assert!(len >= octile(start, goal) - 1e-9);
                    assert_eq!((path[0], *path.last().unwrap()), (start, goal));
                    for w2 in path.windows(2) {
                        assert!(grid.is_free(w2[1]));
                        let legal = (0..NUM_ACTIONS).any(|a| grid.apply(w2[0], a, cc) == Move::To(w2[1]));
                        assert!(legal, "trial {trial}: illegal move {} -> {} (corner cutting {cc})", w2[0], w2[1]);
                    }
                }
                (None, None) => {
                    unreachable += 1;
                    assert!(d.is_infinite(), "trial {trial}: A* found nothing but Dijkstra says {d}");
                }
                _ => panic!("path and length disagree"),
            }
        }
    }
    assert!(reachable > 800 && unreachable > 20, "{reachable} reachable, {unreachable} unreachable");
}

#[test]
fn empty_map_length_is_octile_and_corner_rule_matters() {
    let grid = Grid::new(30, 17);
    let mut astar = AStar::new();
    let (s, g) = (Pos::new(2, 3), Pos::new(27, 15));
    assert!((astar.search(&grid, s, g, false).length.unwrap() - octile(s, g)).abs() < 1e-9);
    // a wall with a one-cell diagonal gap: passable only with corner cutting
    let mut g2 = Grid::new(3, 3);
    g2.set_blocked(Pos::new(1, 0), true);
    g2.set_blocked(Pos::new(0, 1), true);
    g2.set_blocked(Pos::new(2, 1), true);
    g2.set_blocked(Pos::new(1, 2), true);
    assert_eq!(astar.search(&g2, Pos::new(0, 0), Pos::new(1, 1), false).length, None);
    assert_eq!(astar.search(&g2, Pos::new(0, 0), Pos::new(1, 1), true).length, Some(std::f64::consts::SQRT_2));
    assert_eq!(astar.search(&g2, Pos::new(1, 1), Pos::new(1, 1), false).length, Some(0.0));
}
