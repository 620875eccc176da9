//! FabricNet speed: a training step (forward + backward + AdamW) at batch 32, inference of one
//! photo, and each convolution stage with the im2col convolution against candle's stock
//! conv2d. `RAYON_NUM_THREADS` sets the thread count. Used by scripts/bench-net.sh.

use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use fabric_net::conv::Conv;
use fabric_net::model::{FabricNet, NetConfig};
use fabric_net::optim::{AdamW, AdamWConfig};
use std::time::Instant;

fn time<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    t.elapsed().as_secs_f64() * 1000.0 / reps as f64
}

fn main() {
    let dev = Device::Cpu;
    let cfg = NetConfig::default();
    let vm = VarMap::new();
    let net = FabricNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), &cfg).unwrap();
    let mut opt = AdamW::new(vm.data().lock().unwrap().clone(), AdamWConfig::default()).unwrap();
    let b = 32;
    let x = Tensor::rand(0f32, 1.0, (b, 3, 128, 128), &dev).unwrap();
    let step = time(5, || {
        let out = net.forward(&x, &x).unwrap();
        let loss = out.targets.sqr().unwrap().mean_all().unwrap();
        opt.backward_step(&loss).unwrap();
    });
    fabric_net::conv::use_stock_conv2d(true);
    let stock_step = time(5, || {
        let out = net.forward(&x, &x).unwrap();
        let loss = out.targets.sqr().unwrap().mean_all().unwrap();
        opt.backward_step(&loss).unwrap();
    });
    fabric_net::conv::use_stock_conv2d(false);
    let one = Tensor::rand(0f32, 1.0, (1, 3, 128, 128), &dev).unwrap();
    let infer = time(20, || {
        net.forward(&one, &one).unwrap();
    });
    let params: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
    println!("train_step_b32_ms {step:.1}");
    println!("train_step_b32_stock_conv2d_ms {stock_step:.1}");
    println!("train_samples_per_s {:.1}", b as f64 * 1000.0 / step);
    println!("inference_ms {infer:.2}");
    println!("parameters {params}");
    // Stage by stage: ours against stock conv2d, forward + backward.
    for (cin, cout, k, s, p, side) in [
        (3, 32, 4, 4, 0, 128),
        (32, 64, 3, 2, 1, 32),
        (64, 96, 3, 2, 1, 16),
        (96, 128, 3, 1, 1, 8),
    ] {
        let vm = VarMap::new();
        let conv = Conv::new(
            VarBuilder::from_varmap(&vm, DType::F32, &dev),
            cin,
            cout,
            k,
            s,
            p,
        )
        .unwrap();
        let x = Var::from_tensor(&Tensor::rand(0f32, 1.0, (b, cin, side, side), &dev).unwrap())
            .unwrap();
        let ours = time(5, || {
            let y = conv.forward(x.as_tensor()).unwrap();
            y.sum_all().unwrap().backward().unwrap();
        });
        let kernel = conv.stock_kernel().unwrap();
        let stock = time(5, || {
            let y = x.as_tensor().conv2d(&kernel, p, s, 1, 1).unwrap();
            y.sum_all().unwrap().backward().unwrap();
        });
        println!(
            "conv {cin}->{cout} k{k} s{s} at {side}: im2col {ours:.1} ms, stock {stock:.1} ms"
        );
    }
}
