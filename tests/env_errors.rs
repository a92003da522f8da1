//! Bad input gives clear errors, never a panic: N = 0, N above 65536, a ring that is not a
//! multiple of N, a map bank, ring or visited-cells bitsets that do not fit, pair tables without a
//! reachable pair.

use gridnav::env::{EnvConfig, EnvCpu, EnvError, MapBank, MAX_ENVS};
use gridnav::gpu::{self, env::EnvGpu, DeviceKind, GpuError};
use gridnav::map::pairs::PairTable;
use gridnav::map::{Grid, Pos, Preset};

fn small() -> (Grid, PairTable) {
    let g = Grid::new(5, 5);
    let t = PairTable::fixed(&g, Pos::new(0, 0), Pos::new(4, 4)).unwrap();
    (g, t)
}

#[test]
fn bad_environment_counts_and_capacities() {
    let (g, t) = small();
    let ctx = gpu::open(DeviceKind::Software).unwrap();
    for n in [0, MAX_ENVS + 1] {
        let mut c = EnvConfig::new(n, Preset::Clearance);
        c.capacity = n.max(1) * 8;
        let bank = MapBank::new(&[(&g, &t)], &c).unwrap();
        let e = EnvCpu::new(bank.clone(), &c).err().unwrap();
        assert!(matches!(e, EnvError::BadCount { .. }) && e.to_string().contains("between 1 and 65536"), "{e}");
        let e = EnvGpu::new(&ctx, &bank, &c).err().unwrap();
        assert!(matches!(e, EnvError::BadCount { .. }), "{e}");
    }
    let mut c = EnvConfig::new(10, Preset::Clearance);
    c.capacity = 25;
    let bank = MapBank::new(&[(&g, &t)], &c).unwrap();
    let e = EnvCpu::new(bank.clone(), &c).err().unwrap();
    assert!(e.to_string().contains("multiple of the number of environments 10"), "{e}");
    c.capacity = 0;
    assert!(matches!(EnvGpu::new(&ctx, &bank, &c).err().unwrap(), EnvError::BadCapacity { .. }));
    c.capacity = 20;
    c.map_of = Some(vec![1; 10]);
    let e = EnvCpu::new(bank.clone(), &c).err().unwrap();
    assert!(e.to_string().contains("uses map 1 but the bank has 1 maps"), "{e}");
    // the largest N is fine
    let c = EnvConfig::new(MAX_ENVS, Preset::Clearance);
    assert!(EnvGpu::new(&ctx, &bank, &c).is_ok());
    // a Q buffer of the wrong shape
    let c = EnvConfig::new(10, Preset::Clearance);
    let env = EnvGpu::new(&ctx, &bank, &c).unwrap();
    assert!(env.write_q(&ctx, &[0.0; 79]).unwrap_err().to_string().contains("N * 8 = 80"));
}

#[test]
fn a_bank_or_ring_that_does_not_fit_is_refused() {
    let c = EnvConfig::new(1, Preset::Clearance);
    // padding to the largest: 4096x1 and 1x4096 maps pad to 4096x4096 each
    let wide = Grid::new(4096, 1);
    let tall = Grid::new(1, 4096);
    let tw = PairTable::fixed(&wide, Pos::new(0, 0), Pos::new(9, 0)).unwrap();
    let tt = PairTable::fixed(&tall, Pos::new(0, 0), Pos::new(0, 9)).unwrap();
    let e = MapBank::new(&[(&wide, &tw), (&tall, &tt), (&wide, &tw)], &c).unwrap_err();
    assert!(matches!(e, EnvError::Bank(_)) && e.to_string().contains("cells"), "{e}");
    // fits the host bank, not the software adapter's 128 MiB storage binding
    let ctx = gpu::open(DeviceKind::Software).unwrap();
    let tall = Grid::new(1, 1500);
    let tt = PairTable::fixed(&tall, Pos::new(0, 0), Pos::new(0, 9)).unwrap();
    let bank = MapBank::new(&[(&wide, &tw), (&tall, &tt)], &c).unwrap();
    let bytes = (bank.cells.len() * 12) as u64;
    match EnvGpu::new(&ctx, &bank, &c) {
        Err(EnvError::Gpu(GpuError::BufferTooLarge { what, .. })) => assert!(what.contains("map bank"), "{what}"),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => assert!(bytes <= ctx.limits.max_storage_buffer_binding_size as u64),
    }
    drop(bank);
    // a replay ring above the limits
    let (g, t) = small();
    let bank = MapBank::new(&[(&g, &t)], &c).unwrap();
    let mut big = EnvConfig::new(1, Preset::Clearance);
    big.capacity = 40_000_000;
    let e = EnvGpu::new(&ctx, &bank, &big).err().unwrap();
    assert!(e.to_string().contains("env replay ring needs"), "{e}");
    // visited-cells bitsets above the storage binding: 65536 envs x 256 x 256 bits = 512 MiB
    let open = Grid::new(256, 256);
    let to = PairTable::fixed(&open, Pos::new(0, 0), Pos::new(9, 9)).unwrap();
    let mut many = EnvConfig::new(MAX_ENVS, Preset::Clearance);
    many.visits = 3;
    let bank = MapBank::new(&[(&open, &to)], &many).unwrap();
    match EnvGpu::new(&ctx, &bank, &many) {
        Err(EnvError::Gpu(e @ GpuError::BufferTooLarge { .. })) => assert!(
            e.to_string().contains(
                "env.visited (the visited-cells bitsets of visits = 3: 65536 envs x 2048 words for the bank's padded 256x256 cells) needs 536870912 bytes"
            ),
            "{e}"
        ),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => assert!(ctx.limits.max_storage_buffer_binding_size >= 1 << 29),
    }
}

#[test]
fn pair_tables_without_a_reachable_pair_are_refused() {
    let c = EnvConfig::new(1, Preset::Clearance);
    // every free cell isolated: no reachable pair at all
    let mut g = Grid::new(5, 5);
    for y in 0..5 {
        for x in 0..5 {
            if (x + y) % 2 == 1 || x % 2 == 1 {
                g.set_blocked(Pos::new(x, y), true);
            }
        }
    }
    let e = PairTable::random(&g, 10, 1, 0).unwrap_err();
    assert!(e.to_string().contains("no reachable start/goal pair"), "{e}");
    // an empty table handed to the bank
    let (g, _) = small();
    let empty = PairTable { pairs: vec![] };
    let e = MapBank::new(&[(&g, &empty)], &c).unwrap_err();
    assert!(e.to_string().contains("map 0") && e.to_string().contains("empty"), "{e}");
    // a pair on an obstacle, and start = goal
    let mut b = Grid::new(5, 5);
    b.set_blocked(Pos::new(2, 2), true);
    for (s, goal, msg) in [((2, 2), (0, 0), "on an obstacle"), ((1, 1), (1, 1), "same cell"), ((7, 1), (1, 1), "outside")] {
        let t = PairTable {
            pairs: vec![gridnav::map::pairs::Pair { start: Pos::new(s.0, s.1), goal: Pos::new(goal.0, goal.1), optimal: 1.0 }],
        };
        let e = MapBank::new(&[(&b, &t)], &c).unwrap_err();
        assert!(e.to_string().contains(msg), "{e}");
    }
    assert!(MapBank::new(&[], &c).unwrap_err().to_string().contains("at least one map"));
}
