//! 2-D convolution as im2col (a candle CustomOp with col2im as its backward) plus one
//! matmul. candle's stock CPU conv2d backward is slower (docs/results.md measures both).

use candle_core::{Module, Result, Tensor, D};
use candle_nn::{Init, VarBuilder};

/// A k×k convolution with stride s and zero padding p (NCHW), weights as a (k·k·Cin, Cout)
/// matrix ordered (dy, dx, cin).
#[derive(Clone, Debug)]
pub struct Conv {
    weight: Tensor,
    bias: Tensor,
    k: usize,
    stride: usize,
    pad: usize,
    cin: usize,
    cout: usize,
}

impl Conv {
    pub fn new(
        vb: VarBuilder,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
    ) -> Result<Self> {
        let fan_in = (k * k * cin) as f64;
        let bound = (6.0 / fan_in).sqrt(); // He-uniform for ReLU
        let weight = vb.get_with_hints(
            (k * k * cin, cout),
            "weight",
            Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?;
        let bias = vb.get_with_hints(cout, "bias", Init::Const(0.0))?;
        Ok(Self {
            weight,
            bias,
            k,
            stride,
            pad,
            cin,
            cout,
        })
    }

    /// The same weights as candle's conv2d kernel layout (Cout, Cin, k, k), for tests.
    pub fn stock_kernel(&self) -> Result<Tensor> {
        self.weight
            .reshape((self.k, self.k, self.cin, self.cout))?
            .permute((3, 2, 0, 1))?
            .contiguous()
    }

    pub fn bias(&self) -> &Tensor {
        &self.bias
    }

    /// Output side for an input side.
    pub fn out_size(&self, n: usize) -> usize {
        (n + 2 * self.pad - self.k) / self.stride + 1
    }
}

/// Geometry of one im2col unfold.
#[derive(Clone, Copy, Debug)]
struct Unfold {
    b: usize,
    c: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    pad: usize,
    oh: usize,
    ow: usize,
}

impl Unfold {
    /// For output row `r` = (n, oy, ox) and column `q` = (dy, dx, ci): the input index, or
    /// `None` in the zero padding.
    #[inline]
    fn source(
        &self,
        n: usize,
        oy: usize,
        ox: usize,
        dy: usize,
        dx: usize,
    ) -> Option<(usize, usize)> {
        let y = (oy * self.stride + dy) as isize - self.pad as isize;
        let x = (ox * self.stride + dx) as isize - self.pad as isize;
        if y < 0 || x < 0 || y >= self.h as isize || x >= self.w as isize {
            return None;
        }
        let plane = self.h * self.w;
        Some((n * self.c * plane, y as usize * self.w + x as usize))
    }
}

/// im2col as a candle CustomOp: (B, C, H, W) → (B·OH·OW, k·k·C), columns ordered
/// (dy, dx, c). Its backward is col2im (the [`Fold`] op), so the whole convolution is one
/// matmul plus two memory passes.
struct Im2Col(Unfold);
/// col2im: the adjoint of [`Im2Col`], summing each patch entry back into its pixel.
struct Fold(Unfold);

fn f32_slice<'a>(s: &'a candle_core::CpuStorage, l: &candle_core::Layout) -> Result<&'a [f32]> {
    let candle_core::CpuStorage::F32(v) = s else {
        candle_core::bail!("im2col needs f32");
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("im2col needs a contiguous input"),
    }
}

impl candle_core::CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }
    fn cpu_fwd(
        &self,
        s: &candle_core::CpuStorage,
        l: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        use rayon::prelude::*;
        let u = self.0;
        let x = f32_slice(s, l)?;
        let cols = u.k * u.k * u.c;
        let rows = u.b * u.oh * u.ow;
        let plane = u.h * u.w;
        let mut out = vec![0f32; rows * cols];
        out.par_chunks_mut(cols).enumerate().for_each(|(r, row)| {
            let (n, rem) = (r / (u.oh * u.ow), r % (u.oh * u.ow));
            let (oy, ox) = (rem / u.ow, rem % u.ow);
            for dy in 0..u.k {
                for dx in 0..u.k {
                    let base = (dy * u.k + dx) * u.c;
                    if let Some((img, pix)) = u.source(n, oy, ox, dy, dx) {
                        for ci in 0..u.c {
                            row[base + ci] = x[img + ci * plane + pix];
                        }
                    }
                }
            }
        });
        Ok((candle_core::CpuStorage::F32(out), (rows, cols).into()))
    }
    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Fold(self.0))?))
    }
}

impl candle_core::CustomOp1 for Fold {
    fn name(&self) -> &'static str {
        "col2im"
    }
    fn cpu_fwd(
        &self,
        s: &candle_core::CpuStorage,
        l: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        use rayon::prelude::*;
        let u = self.0;
        let g = f32_slice(s, l)?;
        let cols = u.k * u.k * u.c;
        let plane = u.h * u.w;
        let mut out = vec![0f32; u.b * u.c * plane];
        // One image per task: no two tasks write the same pixel.
        out.par_chunks_mut(u.c * plane)
            .enumerate()
            .for_each(|(n, img)| {
                for oy in 0..u.oh {
                    for ox in 0..u.ow {
                        let row = &g[((n * u.oh + oy) * u.ow + ox) * cols..][..cols];
                        for dy in 0..u.k {
                            for dx in 0..u.k {
                                if let Some((_, pix)) = u.source(n, oy, ox, dy, dx) {
                                    let base = (dy * u.k + dx) * u.c;
                                    for ci in 0..u.c {
                                        img[ci * plane + pix] += row[base + ci];
                                    }
                                }
                            }
                        }
                    }
                }
            });
        Ok((
            candle_core::CpuStorage::F32(out),
            (u.b, u.c, u.h, u.w).into(),
        ))
    }
}

/// Use candle's stock conv2d instead of im2col (same weights, same result): for the
/// benchmark in `examples/bench_net.rs`, which measures both on the whole network.
static STOCK_CONV: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

pub fn use_stock_conv2d(on: bool) {
    STOCK_CONV.store(on, std::sync::atomic::Ordering::Relaxed);
}

impl Module for Conv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if STOCK_CONV.load(std::sync::atomic::Ordering::Relaxed) {
            let y = x.conv2d(&self.stock_kernel()?, self.pad, self.stride, 1, 1)?;
            return y.broadcast_add(&self.bias.reshape((1, self.cout, 1, 1))?);
        }
        let (b, c, h, w) = x.dims4()?;
        let (oh, ow) = (self.out_size(h), self.out_size(w));
        let u = Unfold {
            b,
            c,
            h,
            w,
            k: self.k,
            stride: self.stride,
            pad: self.pad,
            oh,
            ow,
        };
        let patches = x.contiguous()?.apply_op1(Im2Col(u))?;
        let y = patches.matmul(&self.weight)?.broadcast_add(&self.bias)?;
        y.reshape((b, oh, ow, self.cout))?.permute((0, 3, 1, 2))
    }
}

/// Group normalisation without running statistics (the same in training and inference).
#[derive(Clone, Debug)]
pub struct GroupNorm {
    groups: usize,
    gamma: Tensor,
    beta: Tensor,
}

impl GroupNorm {
    pub fn new(vb: VarBuilder, channels: usize, groups: usize) -> Result<Self> {
        Ok(Self {
            groups,
            gamma: vb.get_with_hints(channels, "gamma", Init::Const(1.0))?,
            beta: vb.get_with_hints(channels, "beta", Init::Const(0.0))?,
        })
    }
}

impl Module for GroupNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let g = x.reshape((b, self.groups, (c / self.groups) * h * w))?;
        let mean = g.mean_keepdim(D::Minus1)?;
        let centred = g.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        let normed = centred.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
        normed
            .reshape((b, c, h, w))?
            .broadcast_mul(&self.gamma.reshape((1, c, 1, 1))?)?
            .broadcast_add(&self.beta.reshape((1, c, 1, 1))?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};
    use candle_nn::VarMap;

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap()
    }

    #[test]
    fn matches_stock_conv2d_and_its_gradient() {
        let dev = Device::Cpu;
        for (k, s, p, side) in [(3, 2, 1, 17), (3, 1, 1, 9), (4, 4, 0, 16), (1, 1, 0, 5)] {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let conv = Conv::new(vb, 3, 5, k, s, p).unwrap();
            let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, side, side), &dev).unwrap())
                .unwrap();
            let ours = conv.forward(x.as_tensor()).unwrap();
            let stock = x
                .as_tensor()
                .conv2d(&conv.stock_kernel().unwrap(), p, s, 1, 1)
                .unwrap()
                .broadcast_add(&conv.bias().reshape((1, 5, 1, 1)).unwrap())
                .unwrap();
            assert_eq!(ours.dims(), stock.dims(), "k{k} s{s} p{p}");
            assert!(max_diff(&ours, &stock) < 1e-4, "k{k} s{s} p{p}");
            // Gradients with respect to the input and the weights agree too.
            let wsum = Tensor::randn(0f32, 1.0, ours.dims(), &dev).unwrap();
            let g1 = (ours * &wsum)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let g2 = (stock * &wsum)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let dx1 = g1.get(x.as_tensor()).unwrap();
            let dx2 = g2.get(x.as_tensor()).unwrap();
            assert!(max_diff(dx1, dx2) < 1e-3, "dx k{k} s{s} p{p}");
            let w = vm
                .data()
                .lock()
                .unwrap()
                .get("weight")
                .unwrap()
                .as_tensor()
                .clone();
            let dw1 = g1.get(&w).unwrap();
            // Stock gradient reaches the same Var through stock_kernel's permute.
            let dw2 = g2.get(&w).unwrap();
            assert!(max_diff(dw1, dw2) < 1e-3, "dw k{k} s{s} p{p}");
        }
    }
}
