//! The exact reward optimum (value iteration): checked against A* and against its own rollouts,
//! and the DESIGN section 3 finding about the literal `paper-2d` reward reproduced.

use gridnav::map::generate::generate;
use gridnav::map::{Grid, Pos, Preset};
use gridnav::plan::value_iteration::{solve, Model};
use gridnav::plan::AStar;

#[test]
fn shortest_preset_on_an_empty_map_gives_the_astar_length() {
    let grid = Grid::new(12, 9);
    let mut astar = AStar::new();
    let goal = Pos::new(10, 7);
    let model = Model::new(&grid, goal, Preset::Shortest.params(), true);
    let table = solve(&model);
    for start in [Pos::new(0, 0), Pos::new(11, 0), Pos::new(0, 8), Pos::new(5, 3), Pos::new(10, 1)] {
        let r = table.rollout(&model, start, 200);
        let a = astar.search(&grid, start, goal, false).length.unwrap();
        assert!(r.reached_goal, "{start}");
        assert!((r.length - a).abs() < 1e-9, "{start}: VI path {} vs A* {a}", r.length);
    }
}

#[test]
fn optimal_value_equals_the_return_of_its_own_rollout() {
    for preset in [Preset::Clearance, Preset::Shortest] {
        for name in ["paper-10x10-20", "paper-20x20-10", "paper-20x20-30"] {
            let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("maps");
            let grid = gridnav::map::read_map(&dir.join(format!("{name}.map"))).unwrap();
            let row = &gridnav::map::read_scen(&dir.join(format!("{name}.map.scen"))).unwrap()[0];
            let model = Model::new(&grid, row.goal, preset.params(), true);
            let table = solve(&model);
            let r = table.rollout(&model, row.start, 1000);
            assert!(r.reached_goal, "{preset} {name}");
            let v = table.value(row.start);
            assert!((v - r.ret).abs() <= 1e-8 * v.abs().max(1.0), "{preset} {name}: V* {v} vs rollout return {}", r.ret);
            // the reward-optimal path is never shorter than the shortest path
            let a = AStar::new().search(&grid, row.start, row.goal, false).length.unwrap();
            assert!(r.length >= a - 1e-9);
            if preset == Preset::Shortest {
                assert!(r.length <= a * 1.007 + 1e-9, "{name}: shortest preset path {} vs A* {a}", r.length);
            }
        }
    }
}

/// DESIGN section 3: under the literal paper-2d reward the optimum rarely reaches the goal
/// (it loops in safe cells or crashes rather than cross critical cells), while the retuned
/// `clearance` preset reaches it on every map.
#[test]
fn paper_2d_optimum_rarely_reaches_the_goal_and_clearance_always_does() {
    let (mut paper_reached, mut clearance_reached, mut maps) = (0, 0, 0);
    for size in [10, 20] {
        for (k, coverage) in [0.1, 0.2, 0.3].into_iter().enumerate() {
            for seed in 0..4 {
                let g = generate(size, coverage, 1000 + seed * 10 + k as u64).unwrap();
                maps += 1;
                for (preset, count) in [(Preset::Paper2d, &mut paper_reached), (Preset::Clearance, &mut clearance_reached)] {
                    let model = Model::new(&g.grid, g.goal, preset.params(), true);
                    let table = solve(&model);
                    if table.rollout(&model, g.start, 4 * 2 * size).reached_goal {
                        *count += 1;
                    }
                }
            }
        }
    }
    eprintln!("paper-2d optimum reached the goal on {paper_reached}/{maps} maps, clearance on {clearance_reached}/{maps}");
    assert_eq!(clearance_reached, maps);
    assert!(paper_reached * 5 <= maps, "paper-2d reached the goal on {paper_reached}/{maps} maps");
}
