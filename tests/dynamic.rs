//! Moving obstacles shown and raced (issue 14): the replanning baselines of `plan::replan` on
//! hand-built cases (a mover that steps into a corridor from a pocket the scan cannot see, one
//! that stands in the way, one on the goal, none at all), the shipped maps with movers
//! (`maps/dynamic-room-*.map`, each scenario row solvable among the movers, the static A* path
//! hit by them), and their drawing: `render` and `plan --png` with the movers' paths,
//! `plan --gif` and `eval --gif` one frame per step with the movers where they are.

mod common;
use common::{fresh_dir, gridnav};
use gridnav::agent::eval::{greedy_rollout, Query, Reference};
use gridnav::agent::{checkpoint, TrainConfig};
use gridnav::env::OBS_DIM;
use gridnav::map::{self, Grid, Mode, Move, Mover, Movers, Pos};
use gridnav::nn::NetSpec;
use gridnav::plan::aco::AcoParams;
use gridnav::plan::replan::{self, default_step_limit, Planner, ReplanConfig};
use gridnav::plan::spacetime::{self, SpaceTimeConfig};
use gridnav::plan::{AStar, PlanError};
use gridnav::render::anim::{mover_color, ROBOT};
use image::AnimationDecoder;
use std::collections::BTreeMap;
use std::path::Path;

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// A grid from rows of `.` (free) and `@` (blocked).
fn grid(rows: &[&str]) -> Grid {
    let (w, h) = (rows[0].len(), rows.len());
    Grid::from_blocked(w, h, rows.iter().flat_map(|r| r.chars().map(|c| c == '@')).collect())
}

fn cells(v: &[(u32, u32)]) -> Vec<Pos> {
    v.iter().map(|&(x, y)| Pos::new(x, y)).collect()
}

/// A mover as (mode, phase, path cells).
type Spec<'a> = (Mode, u32, &'a [(u32, u32)]);

fn movers(g: &Grid, list: &[Spec]) -> Movers {
    Movers::new(list.iter().map(|&(mode, phase, path)| Mover::new(g, mode, phase, cells(path)).unwrap()).collect()).unwrap()
}

fn aco() -> Planner {
    Planner::Aco { params: AcoParams::default(), seed: 5 }
}

/// The corridor (0,1) .. (6,1) with pockets (3,0) and (3,2), and a mover going
/// (3,0) (3,1) (3,2) (3,1) (3,0) ...: in the corridor at every odd step.
fn corridor() -> (Grid, Movers) {
    let g = grid(&["@@@.@@@", ".......", "@@@.@@@"]);
    let m = movers(&g, &[(Mode::Bounce, 0, &[(3, 0), (3, 1), (3, 2)])]);
    (g, m)
}

#[test]
fn replanning_astar_is_hit_by_a_mover_it_cannot_see_coming() {
    // t=0 at (0,1): the mover is in its pocket (3,0), off every ray: the robot moves east.
    // t=1 at (1,1): the E ray sees the mover at (3,1): the corridor is cut, no plan, the robot
    // stays. t=2: the mover is in the other pocket (3,2), unseen: the robot moves to (2,1).
    // t=3: seen again, it stays. t=4: the mover is at (3,0), unseen (the NE ray from (2,1) stops
    // at the corner (2,0)): the robot steps into (3,1), where the mover arrives at t=5.
    let (g, m) = corridor();
    let (start, goal) = (Pos::new(0, 1), Pos::new(6, 1));
    for wait in [false, true] {
        let r = replan::replan(&g, &m, start, goal, &Planner::AStar, &ReplanConfig { max_steps: 40, wait }).unwrap();
        assert!(r.collided && !r.success);
        assert_eq!(r.collision, Some(Pos::new(3, 1)));
        assert_eq!(r.cells, cells(&[(0, 1), (1, 1), (1, 1), (2, 1), (2, 1)]));
        assert_eq!((r.steps, r.length, r.saw_movers), (5, 2.0, 2));
        assert_eq!((r.waits, r.stuck), if wait { (2, 0) } else { (0, 2) });
        assert_eq!(r.length_ratio, None);
        // the rule's own verdict on that move
        assert_eq!(spacetime::apply(&g, &m.trajectories(), Pos::new(2, 1), 3, 4, false), Move::Collision);
        // the optimum: with waits, enter (3,1) at t=4 just as the mover leaves it (length 6);
        // without, the robot's column parity always meets the mover in (3,1): no path
        assert_eq!(r.optimal_length, if wait { Some(6.0) } else { None });
    }
    // ACO, planning on the same scans, meets the same fate
    let r = replan::replan(&g, &m, start, goal, &aco(), &ReplanConfig { max_steps: 40, wait: true }).unwrap();
    assert!(r.collided);
    assert_eq!(r.collision, Some(Pos::new(3, 1)));
}

#[test]
fn replanning_detours_round_a_mover_it_sees() {
    // a mover that stays on (3,1), in the straight line from (0,1) to (6,1): seen from the start,
    // so the plan goes round it, through row 0 or row 2
    let g = Grid::new(7, 3);
    let m = movers(&g, &[(Mode::Bounce, 0, &[(3, 1)])]);
    let (start, goal) = (Pos::new(0, 1), Pos::new(6, 1));
    for planner in [Planner::AStar, aco()] {
        let r = replan::replan(&g, &m, start, goal, &planner, &ReplanConfig::new(40)).unwrap();
        assert!(r.success && !r.collided, "{}", planner.name());
        assert!(!r.cells.contains(&Pos::new(3, 1)));
        assert_eq!(*r.cells.last().unwrap(), goal);
        assert_eq!(r.cells.len() as u32, r.steps + 1);
        assert!(r.saw_movers >= 1);
        // the static map with the mover as a wall gives the shortest detour, 4 + 2 sqrt 2; the
        // space-time optimum is the same length (it may pass the mover's corners, to no gain)
        let opt = r.optimal_length.unwrap();
        assert!((opt - (4.0 + 2.0 * SQRT2)).abs() < 1e-12, "{opt}");
        if planner == Planner::AStar {
            assert!((r.length - opt).abs() < 1e-12, "{}", r.length);
            assert!((r.length_ratio.unwrap() - 1.0).abs() < 1e-12);
        } else {
            assert!(r.length >= opt - 1e-12 && r.length_ratio.unwrap() >= 1.0 - 1e-12);
        }
    }
    // a mover crossing the robot's row behind it: the replanner goes straight and succeeds
    let m = movers(&g, &[(Mode::Bounce, 0, &[(1, 0), (1, 1), (1, 2)])]);
    let r = replan::replan(&g, &m, Pos::new(2, 1), goal, &Planner::AStar, &ReplanConfig::new(40)).unwrap();
    assert_eq!(r.cells, (2..=6).map(|x| Pos::new(x, 1)).collect::<Vec<_>>());
    assert_eq!((r.success, r.length, r.length_ratio), (true, 4.0, Some(1.0)));
}

#[test]
fn a_mover_on_the_goal_leaves_the_robot_stuck_until_the_limit() {
    let g = Grid::new(5, 1);
    let m = movers(&g, &[(Mode::Bounce, 0, &[(4, 0)])]);
    let r = replan::replan(&g, &m, Pos::new(0, 0), Pos::new(4, 0), &Planner::AStar, &ReplanConfig::new(10)).unwrap();
    assert!(!r.success && !r.collided);
    assert_eq!((r.steps, r.stuck, r.waits, r.length), (10, 10, 0, 0.0));
    assert_eq!(r.cells, vec![Pos::new(0, 0); 11]);
    assert_eq!(r.optimal_length, None);
    // bad queries and settings are errors
    let on_start = movers(&g, &[(Mode::Bounce, 0, &[(0, 0), (1, 0)])]);
    let e = replan::replan(&g, &on_start, Pos::new(0, 0), Pos::new(4, 0), &Planner::AStar, &ReplanConfig::new(10)).unwrap_err();
    assert_eq!(e, PlanError::MoverAt { what: "start", pos: Pos::new(0, 0), t: 0 });
    let e = replan::replan(&g, &m, Pos::new(0, 0), Pos::new(3, 0), &Planner::AStar, &ReplanConfig::new(0)).unwrap_err();
    assert!(matches!(e, PlanError::BadParam(_)), "{e}");
    let bad = Planner::Aco { params: AcoParams { ants: 0, ..Default::default() }, seed: 0 };
    assert!(replan::replan(&g, &m, Pos::new(0, 0), Pos::new(3, 0), &bad, &ReplanConfig::new(5)).is_err());
}

#[test]
fn with_no_movers_replanning_astar_is_plain_astar() {
    let g = map::read_map(Path::new("maps/paper-20x20-20.map")).unwrap();
    let none = Movers::default();
    let mut astar = AStar::new();
    let free: Vec<Pos> = (0..g.len()).map(|i| g.pos(i)).filter(|&p| g.is_free(p)).collect();
    let mut checked = 0;
    for k in 0..30 {
        let (start, goal) = (free[(k * 37) % free.len()], free[(k * 101 + 50) % free.len()]);
        let Some(path) = astar.search(&g, start, goal, false).path else { continue };
        let r = replan::replan(&g, &none, start, goal, &Planner::AStar, &ReplanConfig::new(default_step_limit(&g))).unwrap();
        assert_eq!(r.cells, path, "{start} -> {goal}");
        let len = astar.search(&g, start, goal, false).length.unwrap();
        assert_eq!(r.length.to_bits(), len.to_bits());
        assert_eq!((r.success, r.collided, r.steps as usize, r.saw_movers), (true, false, path.len() - 1, 0));
        assert!((r.optimal_length.unwrap() - len).abs() < 1e-9);
        checked += 1;
        // ACO replanning reaches the goal, never shorter than A*
        if k % 10 == 0 {
            let a = replan::replan(&g, &none, start, goal, &aco(), &ReplanConfig::new(default_step_limit(&g))).unwrap();
            assert!(a.success && a.length >= len - 1e-9, "aco {start} -> {goal}: {} vs {len}", a.length);
        }
    }
    assert!(checked >= 25, "{checked}");
}

/// Follow `path` one cell per step from t = 0; the first step the collision rule refuses.
fn first_hit(g: &Grid, m: &Movers, path: &[Pos]) -> Option<u32> {
    let traj = m.trajectories();
    path.windows(2).enumerate().find_map(|(t, w)| {
        let a = (0..8).find(|&a| g.apply(w[0], a, false) == Move::To(w[1])).unwrap();
        (spacetime::apply(g, &traj, w[0], a, t as u32, false) == Move::Collision).then_some(t as u32)
    })
}

#[test]
fn shipped_room_maps_have_movers_in_the_way_and_solvable_rows() {
    for name in ["dynamic-room-a", "dynamic-room-b"] {
        let path = format!("maps/{name}.map");
        let (g, m) = map::movers_for(Path::new(&path)).unwrap();
        let m = m.unwrap_or_else(|| panic!("{path} has no movers sidecar"));
        assert!(m.len() >= 5, "{name}: {} movers", m.len());
        assert_eq!(m.period(), 24, "{name}");
        let rows = map::read_scen(Path::new(&format!("{path}.scen"))).unwrap();
        assert!(rows.len() >= 4, "{name}: {} rows", rows.len());
        let horizon = default_step_limit(&g);
        let mut astar = AStar::new();
        let mut hit = 0;
        for (i, r) in rows.iter().enumerate() {
            let stat = astar.search(&g, r.start, r.goal, false);
            let static_len = stat.length.unwrap();
            assert!((static_len - r.optimal).abs() < 1e-6, "{name} row {i}: the scen's optimal is the static A* length");
            let st = spacetime::search(&g, &m, r.start, r.goal, &SpaceTimeConfig::new(horizon))
                .unwrap_or_else(|e| panic!("{name} row {i}: space-time A* finds no path: {e}"));
            assert!(st.length >= static_len - 1e-9);
            assert_eq!(first_hit(&g, &m, &st.cells), None, "{name} row {i}: the optimum is collision-free");
            hit += first_hit(&g, &m, &stat.path.unwrap()).is_some() as usize;
        }
        assert!(2 * hit >= rows.len(), "{name}: the movers hit the static A* path of only {hit} of {} rows", rows.len());
    }
}

fn decode_gif(path: &Path) -> Vec<image::Frame> {
    let dec = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap())).unwrap();
    dec.into_frames().collect_frames().unwrap()
}

/// The colour at the centre of cell `p` of a frame at 24 pixels per cell.
fn at(f: &image::Frame, p: Pos) -> [u8; 3] {
    let c = f.buffer().get_pixel(p.x * 24 + 12, p.y * 24 + 12).0;
    [c[0], c[1], c[2]]
}

/// Frame t shows every mover at its cell of step t in its colour (the last mover drawn wins
/// where two share a cell), except on the robot's cell.
fn assert_movers_at(f: &image::Frame, m: &Movers, t: u32, robot: Pos) {
    let cells = m.positions(t);
    for (i, &p) in cells.iter().enumerate() {
        let top = cells.iter().rposition(|&q| q == p).unwrap();
        if p != robot && top == i {
            assert_eq!(at(f, p), mover_color(i), "mover {i} at {p}, t = {t}");
        }
    }
}

#[test]
fn render_and_plan_draw_the_movers() {
    let dir = fresh_dir("dynamic-cli");
    let d = |f: &str| dir.join(f).display().to_string();
    // render: the same map with and without its sidecar
    std::fs::copy("maps/dynamic-room-a.map", d("bare.map")).unwrap();
    let (code, _, err) = gridnav(&["render", "--map", "maps/dynamic-room-a.map", "-o", &d("with.png")]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = gridnav(&["render", "--map", &d("bare.map"), "-o", &d("without.png")]);
    assert_eq!(code, 0, "{err}");
    let with = image::open(d("with.png")).unwrap().to_rgb8();
    let without = image::open(d("without.png")).unwrap().to_rgb8();
    assert!(with.height() > without.height(), "a legend names the movers");
    let (g, m) = map::movers_for(Path::new("maps/dynamic-room-a.map")).unwrap();
    let m = m.unwrap();
    let p0 = m.movers()[0].position(0);
    assert_eq!(with.get_pixel(p0.x * 24 + 12, p0.y * 24 + 12).0, mover_color(0));
    assert_ne!(without.get_pixel(p0.x * 24 + 12, p0.y * 24 + 12).0, mover_color(0));

    // plan: space-time A* by default on a map with movers, its path animated with the movers
    let scen = "maps/dynamic-room-a.map.scen";
    let (code, out, err) = gridnav(&[
        "plan",
        "--map",
        "maps/dynamic-room-a.map",
        "--scen",
        scen,
        "--row",
        "0",
        "--json",
        "--gif",
        &d("st.gif"),
        "--png",
        &d("st.png"),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["algo"], "spacetime");
    let row = &map::read_scen(Path::new(scen)).unwrap()[0];
    let st = spacetime::search(&g, &m, row.start, row.goal, &SpaceTimeConfig::new(default_step_limit(&g))).unwrap();
    assert_eq!(v["length"].as_f64().unwrap().to_bits(), st.length.to_bits());
    assert_eq!(v["arrival"], st.arrival());
    let frames = decode_gif(&dir.join("st.gif"));
    assert_eq!(frames.len(), st.cells.len());
    assert_eq!(frames[0].buffer().dimensions(), (480, 480));
    for t in [0usize, 3, st.cells.len() - 1] {
        assert_eq!(at(&frames[t], st.cells[t]), ROBOT, "robot at t = {t}");
        assert_movers_at(&frames[t], &m, t as u32, st.cells[t]);
    }
    assert!(image::open(d("st.png")).unwrap().height() > 480, "the PNG has a legend strip");

    // the replanning baseline from the command line reports what the library computes
    let (code, out, err) =
        gridnav(&["plan", "--map", "maps/dynamic-room-a.map", "--scen", scen, "--row", "0", "--algo", "replan-astar", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let r = replan::replan(&g, &m, row.start, row.goal, &Planner::AStar, &ReplanConfig::new(default_step_limit(&g))).unwrap();
    assert_eq!((v["reached_goal"].as_bool(), v["collided"].as_bool()), (Some(r.success), Some(r.collided)));
    assert_eq!(v["steps"], r.steps);
    assert_eq!(v["path"].as_array().unwrap().len(), r.cells.len());
    // flags that do not fit the planner are refused
    let (code, _, err) = gridnav(&["plan", "--map", "maps/dynamic-room-a.map", "--scen", scen, "--row", "0", "--wait"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--wait applies to --algo replan-astar and replan-aco only"), "{err}");
    // no arrival within the horizon is bad input (exit 2), as an unreachable goal is for A*
    let (code, _, err) = gridnav(&["plan", "--map", "maps/dynamic-room-a.map", "--scen", scen, "--row", "0", "--horizon", "20"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("is unreachable from start (0, 0) within 20 steps (moving obstacles)"), "{err}");
    // spacetime on a map without movers is the A* length
    let (code, out, err) =
        gridnav(&["plan", "--map", &d("bare.map"), "--start", "0,0", "--goal", "19,19", "--algo", "spacetime", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!((v["length"].as_f64().unwrap() - row.optimal).abs() < 1e-6);
    assert_eq!(v["movers"], 0);
    // astar on a map with movers says it ignores them
    let (code, _, err) = gridnav(&["plan", "--map", "maps/dynamic-room-a.map", "--scen", scen, "--row", "0", "--algo", "astar"]);
    assert_eq!(code, 0);
    assert!(err.contains("ignores the 5 movers"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn eval_gif_animates_the_greedy_rollout_with_the_movers() {
    let dir = fresh_dir("dynamic-eval");
    let ck = dir.join("net.safetensors");
    let spec = NetSpec::mlp(OBS_DIM, 2);
    let params = spec.init(3);
    let meta = BTreeMap::from([("model".to_string(), "mlp".to_string()), ("window".to_string(), "2".to_string())]);
    checkpoint::write(&ck, &checkpoint::named(&spec, &params, ""), &meta).unwrap();
    let gif = dir.join("greedy.gif");
    let map_file = "maps/dynamic-room-b.map";
    let (code, _, err) = gridnav(&[
        "eval",
        "--checkpoint",
        &ck.display().to_string(),
        "--map",
        map_file,
        "--scen",
        "maps/dynamic-room-b.map.scen",
        "--row",
        "2",
        "--gif",
        &gif.display().to_string(),
    ]);
    assert_eq!(code, 0, "{err}");
    // the same greedy rollout through the library: one frame per cell of its path
    let (g, m) = map::movers_for(Path::new(map_file)).unwrap();
    let m = m.unwrap();
    let row = &map::read_scen(Path::new("maps/dynamic-room-b.map.scen")).unwrap()[2];
    let cfg = TrainConfig { model: spec.model, window: 2, ..TrainConfig::default() };
    // the env sees the movers: the rollout is the one among them
    let q = Query::new(&g, row.start, row.goal, &cfg).with_movers(&m);
    let result = greedy_rollout(&spec, &params, &q, &Reference::new(&q).unwrap(), false).unwrap();
    let frames = decode_gif(&gif);
    assert_eq!(frames.len(), result.path.len());
    let last = frames.len() - 1;
    assert_eq!(at(&frames[last], result.path[last]), ROBOT);
    assert_movers_at(&frames[last], &m, last as u32, result.path[last]);
    std::fs::remove_dir_all(&dir).unwrap();
}
