// The mlp model in train mode on the per-sample tape (see gru_train.wgsl): tape
// [x (D) | pre1 (F) | a1 (F) | pre2 (F) | a2 (F) | q (A)], pre-activations overwritten by deltas.
fn train_forward(bl: u32, bg: u32) {
    let rb = bl;
    let xb = bg * N * D + (N - 1u) * D;
    for (var j = 0u; j < D; j++) { rec[ri(rb, IN0 + j)] = win[xb + j]; }
    dense_fwd(rb, DW0, DB0, D, F, IN0, DL0);
    relu_drop(rb, DL0, IN1, F, bg, 0u);
    dense_fwd(rb, DW1, DB1, F, F, IN1, DL1);
    relu_drop(rb, DL1, IN2, F, bg, F);
    dense_fwd(rb, DW2, DB2, F, A, IN2, DL2);
}

fn train_backward(bl: u32, bg: u32) {
    let rb = bl;
    dense_relu_back(rb, DW2, F, A, DL2, IN2, DL1);
    dense_relu_back(rb, DW1, F, F, DL1, IN1, DL0);
}
