//! A kernel runs on the software adapter (the path CI exercises; the GPU with
//! GRIDNAV_TEST_ADAPTER=gpu), across a split dispatch.
mod common;
use common::test_adapter;
use gridnav::gpu::{self, smoke::Smoke, DeviceKind};

#[test]
fn smoke_kernel_runs_on_the_software_adapter() {
    let ctx = gpu::open(test_adapter()).expect("software adapter (run scripts/setup.sh)");
    let software = ctx.info.device_type == wgpu::DeviceType::Cpu;
    assert_eq!(software, test_adapter() == DeviceKind::Software, "{}", ctx.describe());
    let smoke = Smoke::new(&ctx).unwrap();
    // more than 65535 workgroups of 64: exercises the split over y
    let n = 65535 * 64 + 1000;
    let x: Vec<f32> = (0..n).map(|i| (i % 1013) as f32 * 0.5 - 7.0).collect();
    let y = smoke.run(&ctx, &x).unwrap();
    for (i, (a, b)) in x.iter().zip(&y).enumerate() {
        assert_eq!(*b, 2.0 * a + 1.0, "index {i}");
    }
}

#[test]
fn bad_wgsl_is_an_error_not_a_panic() {
    let ctx = gpu::open(test_adapter()).unwrap();
    let err = gpu::Kernel::new(&ctx, "broken", "fn main( {", "main", &[]).err().expect("must fail");
    assert!(err.to_string().contains("kernel broken"), "{err}");
}

#[test]
fn oversized_buffer_is_a_clear_error() {
    let ctx = gpu::open(test_adapter()).unwrap();
    let err = gpu::kernel::storage_zeroed(&ctx, "huge", ctx.limits.max_buffer_size + 4).unwrap_err();
    assert!(err.to_string().contains("max_buffer_size"), "{err}");
}
