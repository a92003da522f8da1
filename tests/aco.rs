//! Ant colony optimisation: finds a path whenever one exists, never gets worse than its own
//! first iteration, reaches the optimum on simple maps, and rejects bad parameters.

use gridnav::map::{Grid, Move, Pos, NUM_ACTIONS};
use gridnav::plan::aco::{plan, AcoParams};
use gridnav::plan::{path_length, AStar};
use rand::{RngExt, SeedableRng};

fn assert_legal(grid: &Grid, path: &[Pos]) {
    for w in path.windows(2) {
        assert!((0..NUM_ACTIONS).any(|a| grid.apply(w[0], a, false) == Move::To(w[1])), "illegal {} -> {}", w[0], w[1]);
    }
}

#[test]
fn finds_a_path_whenever_one_exists_and_never_gets_worse() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let mut astar = AStar::new();
    let params = AcoParams { ants: 10, iterations: 15, ..Default::default() };
    let mut checked = 0;
    while checked < 30 {
        let (w, h) = (rng.random_range(4..13), rng.random_range(4..13));
        let grid = Grid::from_blocked(w, h, (0..w * h).map(|_| rng.random::<f64>() < 0.3).collect());
        let free: Vec<Pos> = (0..grid.len()).map(|i| grid.pos(i)).filter(|p| grid.is_free(*p)).collect();
        if free.len() < 2 {
            continue;
        }
        let (s, g) = (free[rng.random_range(0..free.len())], free[rng.random_range(0..free.len())]);
        let exact = astar.search(&grid, s, g, false).length;
        let r = plan(&grid, s, g, &params, checked as u64).unwrap();
        match exact {
            Some(opt) => {
                let path = r.path.as_ref().expect("ACO must find a path when one exists");
                assert_legal(&grid, path);
                assert_eq!((path[0], *path.last().unwrap()), (s, g));
                let len = r.length.unwrap();
                assert!((path_length(path) - len).abs() < 1e-9);
                assert!(len >= opt - 1e-9, "ACO {len} shorter than the optimum {opt}?");
                // the best-so-far never gets worse than the first iteration's
                let first = r.best_per_iteration[0].expect("some ant of the first iteration arrives");
                assert!(len <= first + 1e-12);
                for w2 in r.best_per_iteration.windows(2) {
                    assert!(w2[1].unwrap() <= w2[0].unwrap() + 1e-12);
                }
            }
            None => assert_eq!(r.path, None),
        }
        checked += 1;
    }
}

#[test]
fn reaches_the_optimum_on_simple_maps() {
    let mut astar = AStar::new();
    // empty room, a wall with a gap, and a U-shaped trap facing the goal
    let empty = Grid::new(10, 10);
    let mut wall = Grid::new(10, 10);
    for y in 0..9 {
        wall.set_blocked(Pos::new(5, y), true);
    }
    let mut trap = Grid::new(12, 12);
    for i in 3..9 {
        trap.set_blocked(Pos::new(8, i), true);
        trap.set_blocked(Pos::new(i, 3), true);
        trap.set_blocked(Pos::new(i, 8), true);
    }
    for (name, grid, s, g) in [
        ("empty", &empty, Pos::new(0, 0), Pos::new(9, 6)),
        ("wall", &wall, Pos::new(0, 0), Pos::new(9, 0)),
        ("trap", &trap, Pos::new(5, 5), Pos::new(11, 6)),
    ] {
        let opt = astar.search(grid, s, g, false).length.unwrap();
        let r = plan(grid, s, g, &AcoParams::default(), 1).unwrap();
        let len = r.length.unwrap();
        assert!((len - opt).abs() < 1e-9, "{name}: ACO {len} vs optimum {opt}");
    }
}

#[test]
fn bad_parameters_and_queries_are_errors() {
    let grid = Grid::new(5, 5);
    let (s, g) = (Pos::new(0, 0), Pos::new(4, 4));
    for p in [
        AcoParams { ants: 0, ..Default::default() },
        AcoParams { rho: 0.0, ..Default::default() },
        AcoParams { rho: 1.5, ..Default::default() },
        AcoParams { beta: f64::NAN, ..Default::default() },
        AcoParams { tau_min: 0.0, ..Default::default() },
    ] {
        let e = plan(&grid, s, g, &p, 0).unwrap_err().to_string();
        assert!(e.contains("out of range"), "{e}");
    }
    assert!(plan(&grid, s, Pos::new(5, 0), &AcoParams::default(), 0).unwrap_err().to_string().contains("outside"));
    // same seed, same result
    let a = plan(&grid, s, g, &AcoParams::default(), 3).unwrap();
    let b = plan(&grid, s, g, &AcoParams::default(), 3).unwrap();
    assert_eq!(a, b);
}

#[test]
fn maps_too_large_for_aco_are_refused_before_allocating() {
    // 4096 x 4096 (the largest map): the pheromone table alone would be 1 GiB
    let big = Grid::new(4096, 4096);
    let e = plan(&big, Pos::new(0, 0), Pos::new(4095, 4095), &AcoParams::default(), 0).unwrap_err().to_string();
    assert!(e.contains("4096x4096") && e.contains("1024 MiB of pheromone") && e.contains("use A*"), "{e}");
    // 2048 x 2048: the table fits, but 20 ants x 60 iterations x 4 x 4.2M moves is over the work limit
    let wide = Grid::new(2048, 2048);
    let e = plan(&wide, Pos::new(0, 0), Pos::new(2047, 2047), &AcoParams::default(), 0).unwrap_err().to_string();
    assert!(e.contains("20132659200 moves") && e.contains("use A*"), "{e}");
    // a 512 x 512 map fits the table; 20 ants x 60 iterations x 4 x 262144 moves is 1.26e9: allowed,
    // and 100x the iterations is over the work limit
    let mid = Grid::new(512, 512);
    let slow = AcoParams { iterations: 6000, ..Default::default() };
    let e = plan(&mid, Pos::new(0, 0), Pos::new(511, 511), &slow, 0).unwrap_err().to_string();
    assert!(e.contains("6000 iterations") && e.contains("moves"), "{e}");
}
