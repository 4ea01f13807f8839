//! ResNet-34's convolutions one by one (batch 16, 3x180x240 input, as `bench_compare`'s
//! `resnet34_infer_b16`): forward time and GFLOP/s of each distinct shape, times how often
//! the network uses it, so a change to the convolution kernels shows where it helps.
//! One JSON line per shape, then the total. `RELOC_AB_VAR=NAME` alternates the runs between
//! the environment variable `NAME` unset (`ms`) and set (`ms_b`), e.g.
//! `RELOC_AB_VAR=BURN_FLEX_NO_DIRECT_CONV` for the patch's direct kernel against im2col.
//!
//! `PASS` picks what is timed: `forward` (the default), `input_grad` (the input's gradient
//! given the output's, the transposed convolution autodiff runs) or `weight_grad` (the
//! weight's gradient, `conv2d_weight_backward`); the backward passes together cost about
//! twice the forward in training. `bench/pytorch/bench_conv.py --pass` times the same on
//! PyTorch (`aten.convolution_backward`).
//!
//! Run: `cargo run --release -p reloc-model --example bench_conv [-- ITERS [BATCH [PASS]]]`.

#[path = "shared/ab_timing.rs"]
mod ab_timing;

use burn::tensor::module::{conv2d, conv2d_weight_backward, conv_transpose2d};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{Device, Distribution, Tensor};

/// One convolution of the network: input `[B, c_in, h, w]`, `c_out` filters of `k`x`k`,
/// `stride`, padding `k / 2`; `uses` how many of it the network has.
struct Shape {
    name: &'static str,
    c_in: usize,
    c_out: usize,
    hw: [usize; 2],
    k: usize,
    stride: usize,
    uses: usize,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut whole = |name: &str, default: usize| -> Result<usize, String> {
        match args.next() {
            Some(s) => s
                .parse()
                .map_err(|e| format!("{name} `{s}`: expected a whole number ({e})")),
            None => Ok(default),
        }
    };
    let iters = whole("ITERS", 5)?;
    let batch = whole("BATCH", 16)?;
    let pass = args.next().unwrap_or_else(|| "forward".into());
    if !["forward", "input_grad", "weight_grad"].contains(&pass.as_str()) {
        return Err(format!("PASS `{pass}`: expected forward, input_grad or weight_grad").into());
    }
    #[rustfmt::skip]
    let shapes = [
        Shape { name: "conv1 7x7/2 3-64", c_in: 3, c_out: 64, hw: [180, 240], k: 7, stride: 2, uses: 1 },
        Shape { name: "layer1 3x3 64-64", c_in: 64, c_out: 64, hw: [45, 60], k: 3, stride: 1, uses: 6 },
        Shape { name: "layer2 3x3/2 64-128", c_in: 64, c_out: 128, hw: [45, 60], k: 3, stride: 2, uses: 1 },
        Shape { name: "layer2 1x1/2 64-128", c_in: 64, c_out: 128, hw: [45, 60], k: 1, stride: 2, uses: 1 },
        Shape { name: "layer2 3x3 128-128", c_in: 128, c_out: 128, hw: [23, 30], k: 3, stride: 1, uses: 7 },
        Shape { name: "layer3 3x3/2 128-256", c_in: 128, c_out: 256, hw: [23, 30], k: 3, stride: 2, uses: 1 },
        Shape { name: "layer3 1x1/2 128-256", c_in: 128, c_out: 256, hw: [23, 30], k: 1, stride: 2, uses: 1 },
        Shape { name: "layer3 3x3 256-256", c_in: 256, c_out: 256, hw: [12, 15], k: 3, stride: 1, uses: 11 },
        Shape { name: "layer4 3x3/2 256-512", c_in: 256, c_out: 512, hw: [12, 15], k: 3, stride: 2, uses: 1 },
        Shape { name: "layer4 1x1/2 256-512", c_in: 256, c_out: 512, hw: [12, 15], k: 1, stride: 2, uses: 1 },
        Shape { name: "layer4 3x3 512-512", c_in: 512, c_out: 512, hw: [6, 8], k: 3, stride: 1, uses: 5 },
    ];
    let device = Device::flex();
    let (mut total_ms, mut total_gflop) = (0.0, 0.0);
    for s in &shapes {
        let x = Tensor::<4>::random(
            [batch, s.c_in, s.hw[0], s.hw[1]],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let w = Tensor::<4>::random(
            [s.c_out, s.c_in, s.k, s.k],
            Distribution::Normal(0.0, 0.1),
            &device,
        );
        let pad = s.k / 2;
        let options = ConvOptions::new([s.stride; 2], [pad; 2], [1, 1], 1);
        let out = conv2d(x.clone(), w.clone(), None, options.clone());
        let [_, _, oh, ow] = out.dims();
        let dy = Tensor::<4>::random(out.dims(), Distribution::Normal(0.0, 1.0), &device);
        // The rows and columns a strided forward dropped, given back by the transposed one.
        let pad_out = [0, 1].map(|i| s.hw[i] + 2 * pad - s.k - (out.dims()[2 + i] - 1) * s.stride);
        let transposed = ConvTransposeOptions::new([s.stride; 2], [pad; 2], pad_out, [1, 1], 1);
        let run = || match pass.as_str() {
            "input_grad" => conv_transpose2d(dy.clone(), w.clone(), None, transposed.clone()),
            "weight_grad" => {
                conv2d_weight_backward(x.clone(), w.clone(), dy.clone(), options.clone())
            }
            _ => conv2d(x.clone(), w.clone(), None, options.clone()),
        };
        assert_eq!(
            run().dims(),
            match pass.as_str() {
                "input_grad" => x.dims(),
                "weight_grad" => w.dims(),
                _ => out.dims(),
            },
            "{}: {pass}'s shape",
            s.name
        );
        let gflop = 2.0 * (batch * s.c_out * oh * ow * s.c_in * s.k * s.k) as f64 * 1e-9;
        let (median, b) = ab_timing::ab_medians_ms(iters, || {
            let _ = run().into_data();
        });
        let b = b.map(|b| format!(",\"ms_b\":{b:.2}")).unwrap_or_default();
        total_ms += median * s.uses as f64;
        total_gflop += gflop * s.uses as f64;
        println!(
            "{{\"conv\":\"{}\",\"pass\":\"{pass}\",\"out\":[{oh},{ow}],\"uses\":{},\"ms\":{median:.2}{b},\"gflop_per_s\":{:.1}}}",
            s.name,
            s.uses,
            gflop / median * 1e3
        );
    }
    println!(
        "{{\"conv\":\"all of ResNet-34\",\"pass\":\"{pass}\",\"ms\":{total_ms:.1},\"gflop_per_s\":{:.1}}}",
        total_gflop / total_ms * 1e3
    );
    Ok(())
}
