//! Safe exploration: random actions drawn only among free moves. Same actions and ring on the
//! software adapter and the CPU reference; with epsilon 1 no move collides.

use gridnav::env::bench::random_grid;
use gridnav::env::{EnvConfig, EnvCpu, MapBank};
use gridnav::gpu::{self, env::EnvGpu, DeviceKind};
use gridnav::map::pairs::PairTable;
use gridnav::map::{Grid, Preset};
use rand::{RngExt, SeedableRng};

#[test]
fn safe_exploration_never_collides_and_matches_on_gpu() {
    let ctx = gpu::open(DeviceKind::Software).expect("software adapter (run scripts/setup.sh)");
    let maps: Vec<(Grid, PairTable)> = [(20usize, 20usize, 0.25, 4u64), (11, 17, 0.3, 5)]
        .iter()
        .map(|&(w, h, c, s)| {
            let g = random_grid(w, h, c, s);
            let t = PairTable::random(&g, 32, 3, s).unwrap();
            (g, t)
        })
        .collect();
    let refs: Vec<(&Grid, &PairTable)> = maps.iter().map(|(g, t)| (g, t)).collect();
    let mut cfg = EnvConfig::new(700, Preset::Clearance);
    cfg.capacity = cfg.n * 16;
    cfg.seed = 77;
    cfg.safe_exploration = true;
    let bank = MapBank::new(&refs, &cfg).unwrap();
    let g = EnvGpu::new(&ctx, &bank, &cfg).unwrap();
    let mut c = EnvCpu::new(bank, &cfg).unwrap();
    // epsilon 1: every action random among free moves, so nothing ever collides
    let mut g = g;
    g.set_epsilon(&ctx, 1.0);
    c.set_epsilon(1.0);
    g.run(&ctx, 16, true);
    c.run(16, true);
    assert_eq!(g.read_ring(&ctx).unwrap(), c.ring);
    let s = c.stats();
    assert_eq!(s.collisions, 0, "{s:?}");
    assert!(s.episodes > 0);
    // epsilon 0.3 from random Q: greedy actions may collide, random ones never
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    g.set_epsilon(&ctx, 0.3);
    c.set_epsilon(0.3);
    for _ in 0..4 {
        let q: Vec<f32> = (0..c.n() * 8).map(|_| rng.random::<f32>()).collect();
        g.write_q(&ctx, &q).unwrap();
        c.q.copy_from_slice(&q);
        g.run(&ctx, 16, true);
        c.run(16, true);
        assert_eq!(g.read_actions(&ctx).unwrap(), c.actions);
        assert_eq!(g.read_ring(&ctx).unwrap(), c.ring);
    }
    assert!(c.stats().collisions > 0, "greedy actions from random Q do collide");
}
