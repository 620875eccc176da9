//! Yarn colour orders read from the photo: stripes and checks (docs/fit.md §5d).
//!
//! The model's two yarn systems have one colour each unless a colour order gives each yarn
//! one of several (params.md, schema version 2). The fit reads an order only where the
//! residual shows stripes (`residual.rs`), in these steps ([`fit_colour_orders`]):
//!
//! 1. **Yarns** (`draft::DraftReader::seen_yarns`): at the fitted lattice, each warp's mean
//!    colour over its column of cells and each weft's over its row, divided by the
//!    one-colour model's local brightness (the cylinder's shading leaves it; stripes stay).
//! 2. **Colours** ([`read_order`]): per system, the yarns' log colours clustered by k-means
//!    for K = 1 to [`MAX_COLOURS`]; a larger K is kept where its clusters lower the
//!    within-cluster scatter to under [`SCATTER_KEPT`] of the last K kept, every pair of
//!    cluster centres lies [`MIN_SEPARATION`] apart (log units: about 15 % in some channel)
//!    and [`SPREADS_APART`] times the yarns' RMS spread around their centres, none is a mix of
//!    two others (a yarn at a stripe's edge), and each cluster holds two yarns.
//! 3. **Order**: the smallest period P, from 2 to half the yarns seen, at which
//!    [`MIN_AGREEMENT`] of the yarn pairs P apart share their colour and no other period
//!    agrees more by [`PERIOD_TIE`]; each position of the
//!    period takes its yarns' majority colour. No period: no order (a stripe wider than half
//!    the view cannot be told from a gradient). A colour that shows only as single yarns
//!    between runs of two different colours is a yarn read across a stripe's edge
//!    ([`edge_colour`]): it is dropped, its yarns given the nearest other colour, and the
//!    period read again.
//! 4. **Albedos** ([`solve_order_albedos`]): with the order in place every pixel is still
//!    linear in the albedos of every colour of both systems; per channel, one scale per
//!    further colour (of its k_d and k_s alike, colour 0 held) is least squares on the
//!    low-frequency view and the crop's mean, solved in the accepted range by coordinate
//!    descent; Gauss–Newton then refines colour 0 and the geometry, and the solve runs
//!    again. The order then enters the fit only where the whole loss falls by more than
//!    [`COLOUR_COST`] of itself per further colour.

use crate::draft::{DraftReader, SeenYarn};
use crate::error::Result;
use crate::objective::Objective;
use crate::optimise::Refined;
use crate::photo::Photo;
use crate::reparam::Layout;
use crate::report::ColourOrderReport;
use fabric_model::params::{ColourRun, YarnColour, YarnParams, ALBEDO_RANGE, MAX_YARN_COLOURS};
use fabric_model::pattern::smallest_repeat;
use fabric_model::{FabricParams, PreparedScene, YarnKind};
use serde::Serialize;

/// Most colours read per yarn system.
pub const MAX_COLOURS: usize = 4;
/// A further colour is kept where the within-cluster scatter falls below this share of the
/// scatter with one colour fewer.
pub const SCATTER_KEPT: f64 = 0.35;
/// Least distance between two colours' centres, in log colour (largest channel).
pub const MIN_SEPARATION: f64 = 0.14;
/// ... and by this many times the yarns' RMS distance from their colour's centre.
pub const SPREADS_APART: f64 = 4.0;
/// Share of yarn pairs one period apart that must share their colour.
pub const MIN_AGREEMENT: f64 = 0.85;
/// Periods whose agreement is within this of the best count as equally good (the smallest
/// wins).
pub const PERIOD_TIE: f64 = 0.02;
/// Fewest yarns a system must show for its order to be read.
pub const MIN_YARNS: usize = 8;
/// The relative fall of the loss each further colour must buy to enter the fit.
pub const COLOUR_COST: f64 = 0.02;

/// One system's colour order as read from its yarns.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OrderReading {
    /// The colour of each yarn of one period, the yarn numbered 0 first (colour 0 is the
    /// most common).
    pub sequence: Vec<u16>,
    /// The colours' mean colours relative to the system's mean (1: the mean), per channel.
    pub relative: Vec<[f64; 3]>,
    /// Yarns seen, and the share of pairs one period apart that share their colour.
    pub yarns: usize,
    pub agreement: f64,
    /// The least log distance between two colours' centres.
    pub separation: f64,
}

impl OrderReading {
    /// The order as runs of the params schema.
    pub fn runs(&self) -> Vec<ColourRun> {
        let mut runs: Vec<ColourRun> = Vec::new();
        for &c in &self.sequence {
            match runs.last_mut() {
                Some(r) if r.colour == c as u32 => r.yarns += 1,
                _ => runs.push(ColourRun {
                    colour: c as u32,
                    yarns: 1,
                }),
            }
        }
        runs
    }

    pub fn colours(&self) -> usize {
        self.relative.len()
    }
}

fn log_colour(rgb: [f64; 3]) -> [f64; 3] {
    rgb.map(|v| v.max(1e-4).ln())
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|c| (a[c] - b[c]).abs()).fold(0.0, f64::max)
}

fn sq_distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|c| (a[c] - b[c]) * (a[c] - b[c])).sum()
}

/// K-means of `points` (weighted) into `k` clusters, seeded by farthest points from the
/// weighted mean (deterministic): the labels, centres and within-cluster scatter.
fn kmeans(points: &[[f64; 3]], weights: &[f64], k: usize) -> (Vec<usize>, Vec<[f64; 3]>, f64) {
    let total: f64 = weights.iter().sum();
    let mean: [f64; 3] = std::array::from_fn(|c| {
        points
            .iter()
            .zip(weights)
            .map(|(p, w)| p[c] * w)
            .sum::<f64>()
            / total
    });
    let mut centres = vec![mean];
    while centres.len() < k {
        let far = (0..points.len())
            .max_by(|&a, &b| {
                let d = |i: usize| {
                    centres
                        .iter()
                        .map(|c| sq_distance(&points[i], c))
                        .fold(f64::INFINITY, f64::min)
                };
                d(a).total_cmp(&d(b))
            })
            .expect("points");
        centres.push(points[far]);
    }
    let mut labels = vec![0; points.len()];
    for _ in 0..50 {
        let mut changed = false;
        for (i, p) in points.iter().enumerate() {
            let best = (0..k)
                .min_by(|&a, &b| {
                    sq_distance(p, &centres[a]).total_cmp(&sq_distance(p, &centres[b]))
                })
                .expect("k ≥ 1");
            changed |= best != labels[i];
            labels[i] = best;
        }
        for (c, centre) in centres.iter_mut().enumerate() {
            let (mut s, mut n) = ([0.0; 3], 0.0);
            for (i, p) in points.iter().enumerate().filter(|(i, _)| labels[*i] == c) {
                (0..3).for_each(|a| s[a] += p[a] * weights[i]);
                n += weights[i];
            }
            if n > 0.0 {
                *centre = s.map(|v| v / n);
            }
        }
        if !changed {
            break;
        }
    }
    let scatter = points
        .iter()
        .zip(&labels)
        .zip(weights)
        .map(|((p, &l), w)| w * sq_distance(p, &centres[l]))
        .sum::<f64>()
        / total;
    (labels, centres, scatter)
}

/// Whether one of `centres` (log colours) is a mix of two others: within [`MIN_SEPARATION`]
/// of the segment between them in linear colour. A yarn at a run's end, half in each
/// colour's stripe (the lattice is a fraction of a yarn off), is such a mix, and where it
/// repeats with the order it makes a colour of its own.
fn has_mixture(centres: &[[f64; 3]]) -> bool {
    let lin: Vec<[f64; 3]> = centres.iter().map(|c| c.map(f64::exp)).collect();
    let k = lin.len();
    (0..k).any(|c| {
        (0..k).any(|a| {
            (a + 1..k).any(|b| {
                if c == a || c == b {
                    return false;
                }
                let d: [f64; 3] = std::array::from_fn(|i| lin[b][i] - lin[a][i]);
                let dd: f64 = d.iter().map(|v| v * v).sum();
                let t = ((0..3).map(|i| (lin[c][i] - lin[a][i]) * d[i]).sum::<f64>()
                    / dd.max(1e-12))
                .clamp(0.15, 0.85);
                let on: [f64; 3] = std::array::from_fn(|i| (lin[a][i] + t * d[i]).max(1e-4).ln());
                distance(&centres[c], &on) < MIN_SEPARATION
            })
        })
    })
}

/// The colours of `yarns` as the criteria of the module's step 2 keep them, one
/// clustering per number of colours kept, fewest first (one colour first): each yarn's
/// label, the centres (log), and the least centre distance.
fn colourings_of(yarns: &[SeenYarn]) -> Vec<(Vec<usize>, Vec<[f64; 3]>, f64)> {
    let points: Vec<[f64; 3]> = yarns.iter().map(|y| log_colour(y.rgb)).collect();
    let weights: Vec<f64> = yarns.iter().map(|y| (y.pixels as f64).sqrt()).collect();
    let one = kmeans(&points, &weights, 1);
    let mut kept = vec![(one.0, one.1, f64::INFINITY)];
    let mut scatter = one.2;
    for k in 2..=MAX_COLOURS.min(yarns.len() / 2) {
        let next = kmeans(&points, &weights, k);
        let sizes: Vec<usize> = (0..k)
            .map(|c| next.0.iter().filter(|&&l| l == c).count())
            .collect();
        let least = least_separation(&next.1);
        // Apart by more than the yarns' own spread: noise split in two stays one colour. The
        // spread is per channel (the scatter sums three), as the separation is measured.
        let apart = least >= MIN_SEPARATION.max(SPREADS_APART * (next.2 / 3.0).sqrt());
        // Three colours merged into two are neither tight nor apart: larger K is still tried.
        if next.2 < SCATTER_KEPT * scatter
            && apart
            && sizes.iter().all(|&n| n >= 2)
            && !has_mixture(&next.1)
        {
            scatter = next.2;
            kept.push((next.0, next.1, least));
        }
    }
    kept
}

/// The colour order of one system's `yarns` (module steps 2 and 3): `None` with one colour,
/// too few yarns, or no period. The most colours kept whose order repeats stand: where the
/// yarns of one colour vary along the view (shading the one-colour model does not make,
/// yarns two pixels wide aliased against the pixels), a further cluster may split a colour
/// without a period, where fewer colours have one. A colour that shows only as single
/// yarns between two runs of other colours ([`edge_colour`]) is dropped, its yarns given
/// the nearest other colour, and the order read again.
pub fn read_order(yarns: &[SeenYarn]) -> Option<OrderReading> {
    // Yarns barely seen (the view's edge) carry noise, not colour; a yarn that returns
    // almost no light (the fabric's edge, a hole) is no colour either, and one such yarn
    // took a cluster of its own at every K, which its single member then refused.
    let most = yarns.iter().map(|y| y.pixels).max()?;
    let brightest = |y: &SeenYarn| y.rgb.iter().copied().fold(0.0, f64::max);
    let mut levels: Vec<f64> = yarns.iter().map(brightest).collect();
    levels.sort_by(f64::total_cmp);
    let median = levels[levels.len() / 2];
    let yarns: Vec<SeenYarn> = yarns
        .iter()
        .copied()
        .filter(|y| y.pixels * 4 >= most && brightest(y) >= 0.05 * median)
        .collect();
    if yarns.len() < MIN_YARNS {
        return None;
    }
    colourings_of(&yarns)
        .into_iter()
        .rev()
        .find_map(|(labels, centres, separation)| order_with(&yarns, labels, centres, separation))
}

/// The order of `yarns` clustered as `labels` around `centres`, its edge colours dropped
/// one at a time ([`read_order`]).
fn order_with(
    yarns: &[SeenYarn],
    mut labels: Vec<usize>,
    mut centres: Vec<[f64; 3]>,
    mut separation: f64,
) -> Option<OrderReading> {
    loop {
        if centres.len() < 2 {
            return None;
        }
        let (reading, by_count) = order_of(yarns, &labels, &centres, separation)?;
        let Some(edge) = edge_colour(&reading.sequence) else {
            return Some(reading);
        };
        (labels, centres, separation) = without_colour(yarns, &centres, by_count[edge as usize]);
    }
}

/// Module step 3 for yarns clustered as `labels` around `centres`: the order, and the
/// clusters in the order's colour numbering (most common first).
fn order_of(
    yarns: &[SeenYarn],
    labels: &[usize],
    centres: &[[f64; 3]],
    separation: f64,
) -> Option<(OrderReading, Vec<usize>)> {
    let k = centres.len();
    // Colour 0 is the most common.
    let mut by_count: Vec<usize> = (0..k).collect();
    by_count.sort_by_key(|&c| std::cmp::Reverse(labels.iter().filter(|&&l| l == c).count()));
    let rank: Vec<usize> = (0..k)
        .map(|c| by_count.iter().position(|&x| x == c).unwrap())
        .collect();
    let label_of: std::collections::BTreeMap<i64, usize> = yarns
        .iter()
        .zip(labels)
        .map(|(y, &l)| (y.yarn, rank[l]))
        .collect();
    let (first, last) = (yarns[0].yarn, yarns[yarns.len() - 1].yarn);
    let span = (last - first + 1) as usize;
    let agreements: Vec<(usize, f64)> = (2..=span / 2)
        .filter_map(|p| {
            let (mut same, mut pairs) = (0usize, 0usize);
            for (&j, &l) in &label_of {
                if let Some(&m) = label_of.get(&(j + p as i64)) {
                    pairs += 1;
                    same += usize::from(l == m);
                }
            }
            (pairs >= MIN_YARNS).then(|| (p, same as f64 / pairs as f64))
        })
        .collect();
    // A period one yarn off still agrees everywhere but at the runs' ends (a 21-yarn order
    // read at 20 agrees on 90 %): the smallest period within a whisker of the best
    // agreement, which its multiples share.
    let top = agreements.iter().map(|a| a.1).fold(0.0, f64::max);
    let (period, agreement) = agreements
        .into_iter()
        .find(|&(_, a)| a >= MIN_AGREEMENT && a >= top - PERIOD_TIE)?;
    let sequence: Vec<u16> = (0..period as i64)
        .map(|r| {
            let mut votes = vec![0usize; k];
            for (&j, &l) in &label_of {
                if j.rem_euclid(period as i64) == r {
                    votes[l] += 1;
                }
            }
            (0..k).max_by_key(|&c| votes[c]).unwrap() as u16
        })
        .collect();
    if (0..k as u16).any(|c| !sequence.contains(&c)) {
        return None;
    }
    // Relative colours: the centres over the yarns' mean.
    let mean: [f64; 3] =
        std::array::from_fn(|c| yarns.iter().map(|y| y.rgb[c]).sum::<f64>() / yarns.len() as f64);
    let relative = by_count
        .iter()
        .map(|&c| std::array::from_fn(|a| centres[c][a].exp() / mean[a].max(1e-6)))
        .collect();
    Some((
        OrderReading {
            sequence,
            relative,
            yarns: yarns.len(),
            agreement,
            separation,
        },
        by_count,
    ))
}

/// A colour of the cyclic `sequence` each of whose runs is one yarn between runs of two
/// different colours: a yarn read across a stripe's edge, half in each, not a colour of its
/// own (a single accent yarn lies between runs of one colour). On a striped render
/// (`scripts/eval-colours.sh`, photo 9) a 34-yarn order of three colours read as
/// 0×10/3×1/2×11/3×1/1×10.
pub fn edge_colour(sequence: &[u16]) -> Option<u16> {
    let n = sequence.len();
    let colours = sequence.iter().copied().max()? + 1;
    (0..colours).find(|&c| {
        let at: Vec<usize> = (0..n).filter(|&i| sequence[i] == c).collect();
        !at.is_empty()
            && at.iter().all(|&i| {
                let before = sequence[(i + n - 1) % n];
                let after = sequence[(i + 1) % n];
                before != c && after != c && before != after
            })
    })
}

/// `yarns` clustered around `centres` less cluster `drop`: each yarn's label the nearest
/// remaining centre, and the least distance between those.
fn without_colour(
    yarns: &[SeenYarn],
    centres: &[[f64; 3]],
    drop: usize,
) -> (Vec<usize>, Vec<[f64; 3]>, f64) {
    let kept: Vec<[f64; 3]> = (0..centres.len())
        .filter(|&c| c != drop)
        .map(|c| centres[c])
        .collect();
    let labels = yarns
        .iter()
        .map(|y| {
            let p = log_colour(y.rgb);
            (0..kept.len())
                .min_by(|&a, &b| sq_distance(&p, &kept[a]).total_cmp(&sq_distance(&p, &kept[b])))
                .unwrap_or(0)
        })
        .collect();
    let separation = least_separation(&kept);
    (labels, kept, separation)
}

/// The least distance between two of `centres` (infinite for fewer than two).
fn least_separation(centres: &[[f64; 3]]) -> f64 {
    let k = centres.len();
    (0..k)
        .flat_map(|a| (a + 1..k).map(move |b| (a, b)))
        .map(|(a, b)| distance(&centres[a], &centres[b]))
        .fold(f64::INFINITY, f64::min)
}

/// `p` with `orders` (warp, weft) in place, each colour started at the system's albedos
/// times its relative colour.
pub fn with_orders(p: &FabricParams, orders: [Option<&OrderReading>; 2]) -> FabricParams {
    let mut q = p.without_colour_orders();
    for (y, order) in [&mut q.warp, &mut q.weft].into_iter().zip(orders) {
        let Some(o) = order else { continue };
        // The one-colour answer's albedos are the colours' mix: each colour starts at them
        // times its colour over the yarns' mean.
        let scaled = |v: [f64; 3], r: &[f64; 3]| -> [f64; 3] {
            std::array::from_fn(|c| (v[c] * r[c]).clamp(ALBEDO_RANGE.min, ALBEDO_RANGE.max))
        };
        let (kd, ks) = (y.diffuse, y.specular);
        y.colours = o.relative[1..]
            .iter()
            .take(MAX_YARN_COLOURS - 1)
            .map(|r| YarnColour {
                diffuse: scaled(kd, r),
                specular: scaled(ks, r),
            })
            .collect();
        y.diffuse = scaled(kd, &o.relative[0]);
        y.specular = scaled(ks, &o.relative[0]);
        y.colour_order = o.runs();
    }
    q
}

/// The colours of a fabric with colour orders, (system, colour) pairs, warp's first.
fn slots(p: &FabricParams) -> Vec<(YarnKind, usize)> {
    [YarnKind::Warp, YarnKind::Weft]
        .into_iter()
        .flat_map(|k| (0..p.yarn(k).colour_count()).map(move |c| (k, c)))
        .collect()
}

fn colour_mut(
    p: &mut FabricParams,
    kind: YarnKind,
    colour: usize,
) -> (&mut [f64; 3], &mut [f64; 3]) {
    let y = match kind {
        YarnKind::Warp => &mut p.warp,
        YarnKind::Weft => &mut p.weft,
    };
    match colour {
        0 => (&mut y.diffuse, &mut y.specular),
        k => {
            let c = &mut y.colours[k - 1];
            (&mut c.diffuse, &mut c.specular)
        }
    }
}

/// `p`'s further colours (c ≥ 1 of each system), each channel scaled (k_d and k_s alike),
/// solved on the low-frequency view and the crop's mean at `p`'s geometry and `gain`
/// (module step 4), colour 0 of each system held: colour 0 and the other system share every
/// low-frequency pixel (a twill's pixel is ¾ warp, ¼ weft), so solved with them the
/// further colours trade against them; the Gauss–Newton refinement moves colour 0 with the
/// texture in view. One scale per colour and channel, not k_d and k_s apart: their lobes
/// look alike at the low frequencies, and solving them apart traded one for the other until
/// the texture term was 37 times worse (docs/results.md, "Yarn colour orders").
pub fn solve_order_albedos(
    objective: &Objective,
    p: &FabricParams,
    gain: f64,
) -> Result<FabricParams> {
    let slots: Vec<(YarnKind, usize)> = slots(p).into_iter().filter(|s| s.1 > 0).collect();
    let n = slots.len();
    if n == 0 {
        return Ok(p.clone());
    }
    // Per channel, a row per pixel: each further colour's contribution at its current
    // albedos, and the held colours' together (mean over the pixel's samples).
    type PixelRow = [(Vec<f64>, f64); 3];
    let rows_of = |st: &fabric_model::RenderSettings| -> Result<Vec<PixelRow>> {
        let lobes = objective.view_lobes(p, st)?;
        let spp = st.spp as f64;
        Ok(lobes
            .chunks(st.spp as usize)
            .map(|px| {
                let mut row: PixelRow = std::array::from_fn(|_| (vec![0.0; n], 0.0));
                for l in px.iter().flatten() {
                    let (kd, ks) = p.yarn(l.kind).colour(l.colour as usize);
                    let slot = slots.iter().position(|&s| s == (l.kind, l.colour as usize));
                    for c in 0..3 {
                        let v = (kd[c] * l.diffuse as f64 + ks[c] * l.specular as f64) / spp;
                        match slot {
                            Some(s) => row[c].0[s] += v,
                            None => row[c].1 += v,
                        }
                    }
                }
                row
            })
            .collect())
    };
    let lf = rows_of(&objective.lf)?;
    let crop = rows_of(&objective.crop)?;
    let s2 = objective.lf_scale * objective.lf_scale;
    let mut q = p.clone();
    for c in 0..3 {
        let m = crop.len().max(1) as f64;
        let crop_mean: Vec<f64> = (0..n)
            .map(|j| crop.iter().map(|r| r[c].0[j]).sum::<f64>() / m)
            .collect();
        let crop_held = crop.iter().map(|r| r[c].1).sum::<f64>() / m;
        // ½aᵀHa − bᵀa of the gain-scaled rows, the held colours' part on the target's side.
        let mut h = vec![vec![0.0; n]; n];
        let mut b = vec![0.0; n];
        let mut add = |row: &[f64], held: f64, target: f64, w2: f64| {
            let rest = target - gain * held;
            for j in 0..n {
                b[j] += w2 * gain * row[j] * rest;
                for l in 0..n {
                    h[j][l] += w2 * gain * gain * row[j] * row[l];
                }
            }
        };
        for &i in &objective.lf_mask {
            add(&lf[i][c].0, lf[i][c].1, objective.lf_target[i][c], 1.0 / s2);
        }
        let (_, w) = objective.colour_weight(c);
        add(&crop_mean, crop_held, objective.colour_target[c], w * w);
        // Scales that keep every albedo in [0, 1]: up to 1 over the larger of k_d and k_s.
        let most: Vec<f64> = slots
            .iter()
            .map(|&(kind, colour)| {
                let (kd, ks) = p.yarn(kind).colour(colour);
                1.0 / kd[c].max(ks[c]).max(1e-6)
            })
            .collect();
        let mut a = vec![1.0; n];
        box_quadratic_descent(&h, &b, &mut a, 0.0, &most);
        for (s, &(kind, colour)) in slots.iter().enumerate() {
            let (kd, ks) = colour_mut(&mut q, kind, colour);
            kd[c] = (kd[c] * a[s]).clamp(ALBEDO_RANGE.min, ALBEDO_RANGE.max);
            ks[c] = (ks[c] * a[s]).clamp(ALBEDO_RANGE.min, ALBEDO_RANGE.max);
        }
    }
    Ok(q)
}

/// The view for reading orders holds this many cells of the coarser system per side (an
/// order seen twice over: runs of up to a dozen yarns, a few runs)...
const ORDER_VIEW_CELLS: u32 = 160;
/// ... within this many pixels (the view's pixels and one render of it: about 100 MB).
const ORDER_VIEW_MAX_SIDE: u32 = 1024;

/// The module's steps on the fit's answer `chosen`, seen through `ps` (the fit's scene with
/// the answer's gain): the answer with the orders that pay for their colours, or `None`,
/// and what was read and why.
pub fn fit_colour_orders(
    photo: &Photo,
    ps: &PreparedScene,
    objective: &Objective,
    layout: &Layout,
    chosen: &Refined,
    seed: u64,
) -> Result<(Option<Refined>, ColourOrderReport)> {
    let p = &chosen.params;
    let mut report = ColourOrderReport {
        warp: None,
        weft: None,
        loss_without: chosen.terms.total,
        loss_with: None,
        cost_per_colour: COLOUR_COST,
        entered: false,
        reason: String::new(),
    };
    let densities = [p.warp.density, p.weft.density];
    let reader = DraftReader::with_view(
        photo,
        ps,
        p,
        crate::fit::MAX_READ_DRAFT,
        seed,
        ORDER_VIEW_CELLS,
        ORDER_VIEW_MAX_SIDE,
    )?;
    let Some(reader) = reader else {
        report.reason =
            "the scene shows too little fabric at the photo's centre to see its yarns".into();
        return Ok((None, report));
    };
    let seen = reader.seen_yarns(densities)?;
    report.warp = read_order(&seen[0]);
    report.weft = read_order(&seen[1]);
    // Each system's order alone and both: the lowest loss after its colours' cost.
    let mut tries: Vec<[Option<&OrderReading>; 2]> = Vec::new();
    match (&report.warp, &report.weft) {
        (None, None) => {
            report.reason = format!(
                "no colour order in the yarns ({} warps, {} wefts seen): one colour each, or stripes wider than half the view",
                seen[0].len(),
                seen[1].len()
            );
            return Ok((None, report));
        }
        (Some(w), None) => tries.push([Some(w), None]),
        (None, Some(f)) => tries.push([None, Some(f)]),
        (Some(w), Some(f)) => {
            tries.push([Some(w), Some(f)]);
            tries.push([Some(w), None]);
            tries.push([None, Some(f)]);
        }
    }
    let base = chosen.terms.total;
    let mut best: Option<(f64, Refined)> = None;
    for orders in tries {
        let refined = refine_with_orders(objective, layout, with_orders(p, orders), chosen)?;
        let extra = [&refined.params.warp, &refined.params.weft]
            .iter()
            .map(|y| y.colour_count() - 1)
            .sum::<usize>();
        let score = refined.terms.total + COLOUR_COST * base * extra as f64;
        if best.as_ref().is_none_or(|b| score < b.0) {
            best = Some((score, refined));
        }
    }
    let (score, refined) = best.expect("one order at least");
    report.loss_with = Some(refined.terms.total);
    report.entered = score < base;
    report.reason = if report.entered {
        format!(
            "the orders lower the loss from {base:.4e} to {:.4e}, more than their colours cost ({:.0} % of the loss each)",
            refined.terms.total,
            COLOUR_COST * 100.0
        )
    } else {
        format!(
            "the orders' loss {:.4e} against {base:.4e} does not pay for their colours ({:.0} % of the loss each)",
            refined.terms.total,
            COLOUR_COST * 100.0
        )
    };
    Ok((report.entered.then_some(refined), report))
}

/// Gauss–Newton iterations of the answer with the orders in place: the geometry the
/// one-colour fit chose explained the stripes' texture with its yarns, and must give it back.
pub const ORDER_ITERATIONS: u64 = 10;

/// `start` (the answer with orders) with its colours solved, refined, and solved again, each
/// step kept where the whole loss falls. The refinement moves colour 0 and the geometry (the
/// further colours are constants of the Jacobian, docs/model.md), the solves the further
/// colours.
fn refine_with_orders(
    objective: &Objective,
    layout: &Layout,
    start: FabricParams,
    chosen: &Refined,
) -> Result<Refined> {
    let at = |params: FabricParams, gain: f64| -> Result<Refined> {
        let terms = objective.evaluate(layout, &params, gain, false)?.terms;
        Ok(Refined {
            params,
            gain,
            terms,
            ..chosen.clone()
        })
    };
    let solved = solve_colours(objective, layout, at(start, chosen.gain)?)?;
    let refined = crate::optimise::refine(
        objective,
        layout,
        &solved.params,
        solved.gain,
        crate::optimise::Method::GaussNewton,
        ORDER_ITERATIONS,
        None,
    )?;
    let refined = if refined.terms.total < solved.terms.total {
        refined
    } else {
        solved
    };
    solve_colours(objective, layout, refined)
}

/// `r` with its colours moved toward their least-squares solve ([`solve_order_albedos`]) by
/// the share of the way (all, half, a quarter) that lowers the whole loss most, or as it
/// was: the solve sees the low frequencies and the mean, not the texture bands.
fn solve_colours(objective: &Objective, layout: &Layout, r: Refined) -> Result<Refined> {
    let target = solve_order_albedos(objective, &r.params, r.gain)?;
    let mut best = r;
    let from = best.params.clone();
    for t in [1.0, 0.5, 0.25] {
        let mut q = from.clone();
        for (kind, colour) in slots(&from) {
            let (a_kd, a_ks) = from.yarn(kind).colour(colour);
            let (b_kd, b_ks) = target.yarn(kind).colour(colour);
            let (kd, ks) = colour_mut(&mut q, kind, colour);
            for c in 0..3 {
                kd[c] = a_kd[c] + t * (b_kd[c] - a_kd[c]);
                ks[c] = a_ks[c] + t * (b_ks[c] - a_ks[c]);
            }
        }
        let terms = objective.evaluate(layout, &q, best.gain, false)?.terms;
        if terms.total < best.terms.total {
            best = Refined {
                params: q,
                terms,
                ..best
            };
        }
    }
    Ok(best)
}

/// Whether two yarn systems have the same colour order up to a shift of the yarns'
/// numbering (one colour each counts as the same order), their colours aside.
pub fn same_order_up_to_shift(a: &YarnParams, b: &YarnParams) -> bool {
    // The smallest repeat of each sequence, as the one-row draft it also is (colours < 16).
    let reduce = |y: &YarnParams| -> Vec<u8> {
        let row: Vec<u8> = y.colour_sequence().iter().map(|&c| c as u8).collect();
        smallest_repeat(&[row]).pop().unwrap_or_default()
    };
    let (x, y) = (reduce(a), reduce(b));
    // One colour reduces to a single yarn (or nothing, without an order).
    if x.len() <= 1 || y.len() <= 1 {
        return x.len() <= 1 && y.len() <= 1;
    }
    if x.len() != y.len() {
        return false;
    }
    let n = x.len();
    // Colours may be numbered differently: the same partition of the yarns, shifted.
    (0..n).any(|d| {
        let mut map = std::collections::BTreeMap::new();
        let mut back = std::collections::BTreeMap::new();
        (0..n).all(|i| {
            let (u, v) = (x[i], y[(i + d) % n]);
            *map.entry(u).or_insert(v) == v && *back.entry(v).or_insert(u) == u
        })
    })
}

/// Minimise ½aᵀHa − bᵀa over lo ≤ a ≤ hi by coordinate descent from `a` (H symmetric,
/// positive semi-definite: each step is exact along its coordinate, so the value never
/// rises; a coordinate no pixel sees keeps its value).
fn box_quadratic_descent(h: &[Vec<f64>], b: &[f64], a: &mut [f64], lo: f64, hi: &[f64]) {
    let n = a.len();
    for _ in 0..500 {
        let mut moved = 0.0f64;
        for j in 0..n {
            if h[j][j] <= 1e-300 {
                continue;
            }
            let g: f64 = (0..n).map(|l| h[j][l] * a[l]).sum::<f64>() - b[j];
            let next = (a[j] - g / h[j][j]).clamp(lo, hi[j]);
            moved = moved.max((next - a[j]).abs());
            a[j] = next;
        }
        if moved < 1e-9 {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether reading `r` is the order of `truth` up to a shift of the yarns.
    fn reads_as(r: &OrderReading, truth: &YarnParams) -> bool {
        let mut read = truth.clone();
        read.colour_order = r.runs();
        read.colours = vec![truth.colours[0].clone(); r.colours() - 1];
        same_order_up_to_shift(&read, truth)
    }

    fn yarns_of(colour: impl Fn(i64) -> [f64; 3], n: i64, noise: f64) -> Vec<SeenYarn> {
        (-n / 2..n / 2)
            .map(|j| {
                // A fixed, yarn-dependent wobble stands in for the photo's noise.
                let wobble = 1.0 + noise * (((j * 7919) % 13) as f64 / 6.0 - 1.0);
                SeenYarn {
                    yarn: j,
                    rgb: colour(j).map(|v| v * wobble),
                    pixels: 40,
                }
            })
            .collect()
    }

    /// A gingham's order (5 dark, 3 light) comes back as its sequence from yarn 0, a
    /// three-colour order too; one colour with noise and a gradient is no order.
    #[test]
    fn orders_are_read_from_yarn_colours() {
        let dark = [0.1, 0.12, 0.4];
        let light = [0.8, 0.8, 0.75];
        let gingham = |j: i64| if j.rem_euclid(8) < 5 { dark } else { light };
        let r = read_order(&yarns_of(gingham, 60, 0.04)).unwrap();
        assert_eq!(r.sequence, vec![0, 0, 0, 0, 0, 1, 1, 1]);
        assert_eq!(r.runs().len(), 2);
        assert!(r.relative[1][0] > 3.0 * r.relative[0][0]);
        let three = |j: i64| match j.rem_euclid(10) {
            0..=3 => dark,
            4..=5 => light,
            _ => [0.5, 0.1, 0.1],
        };
        let r = read_order(&yarns_of(three, 80, 0.03)).unwrap();
        assert_eq!(r.colours(), 3);
        assert_eq!(r.sequence.len(), 10);
        assert_eq!(r.sequence[0], 0);
        assert_eq!(r.sequence[4], r.sequence[5]);
        assert!(read_order(&yarns_of(|_| dark, 60, 0.08)).is_none());
        // A 21-yarn order, not the 20 that agrees on all but its runs' ends; a yarn at each
        // run's end half in each colour is no colour of its own.
        let long = |j: i64| match j.rem_euclid(21) {
            0 | 12 => [0.45, 0.46, 0.575],
            1..=11 => dark,
            _ => light,
        };
        let r = read_order(&yarns_of(long, 120, 0.02)).unwrap();
        assert_eq!((r.sequence.len(), r.colours()), (21, 2), "{:?}", r.sequence);
        // Three colours, each run's end yarn half in each neighbour: three colours, not
        // four; a single accent yarn between runs of one colour stays a colour.
        // (The colours of a striped render's read weft, eval-colours photo 9.)
        let (green, blue, magenta) = ([0.35, 0.77, 0.42], [0.58, 0.61, 0.75], [0.56, 0.12, 0.33]);
        let half = |a: [f64; 3], b: [f64; 3]| std::array::from_fn(|c| 0.5 * (a[c] + b[c]));
        let edges = |j: i64| match j.rem_euclid(34) {
            0..=9 => green,
            10 => half(green, magenta),
            11..=21 => magenta,
            22 => half(magenta, blue),
            _ => blue,
        };
        let r = read_order(&yarns_of(edges, 200, 0.01)).unwrap();
        assert_eq!((r.sequence.len(), r.colours()), (34, 3), "{:?}", r.sequence);
        assert_eq!(edge_colour(&[0, 0, 3, 2, 2, 3, 1, 1]), Some(3));
        assert_eq!(edge_colour(&[0, 0, 0, 1, 0, 0, 2, 2]), None);
        let gradient = |j: i64| dark.map(|v| v * (1.0 + 0.01 * j as f64));
        assert!(read_order(&yarns_of(gradient, 60, 0.0)).is_none());
        // Too few yarns: no reading.
        assert!(read_order(&yarns_of(gingham, 6, 0.0)).is_none());
    }

    /// Orders as striped renders' yarns read (`scripts/eval-colours.sh`, photos 2 and 11):
    /// three colours under a shading of ±10 % along the view that the one-colour model did
    /// not make (their spread is per channel, as their separation); two colours whose
    /// yarns, two or three pixels wide, fall darker and lighter as they beat with the pixel
    /// grid, where four clusters split each colour in two without a period and the two
    /// colours stand.
    #[test]
    fn orders_survive_shading_and_aliasing() {
        let (a, b, c) = ([1.3, 0.6, 1.4], [1.3, 0.28, 0.7], [0.72, 1.04, 0.93]);
        let shaded = |j: i64| {
            let colour = match j.rem_euclid(28) {
                0..=3 => b,
                4..=13 | 23..=27 => a,
                _ => c,
            };
            let shade = 1.0 + 0.1 * (j as f64 * std::f64::consts::TAU / 160.0).sin();
            colour.map(|v| v * shade)
        };
        let r = read_order(&yarns_of(shaded, 160, 0.04)).expect("three colours");
        assert_eq!((r.sequence.len(), r.colours()), (28, 3), "{:?}", r.sequence);
        let aliased = |j: i64| {
            // Which yarns fall darker follows the pixels, not the order: no period.
            let odd = fabric_model::noise::splitmix64(j as u64) & 1 == 1;
            match (j.rem_euclid(25) < 12, odd) {
                (true, false) => [0.43, 0.22, 1.08],
                (true, true) => [0.31, 0.074, 1.05],
                (false, false) => [0.72, 1.37, 0.43],
                (false, true) => [0.6, 1.34, 0.22],
            }
        };
        let r = read_order(&yarns_of(aliased, 400, 0.02)).expect("two colours");
        assert_eq!((r.sequence.len(), r.colours()), (25, 2), "{:?}", r.sequence);
        assert_eq!(r.sequence.iter().filter(|&&x| x == 1).count(), 12);
    }

    /// A gingham render read at the one-colour fabric's lattice (its colours the yarns'
    /// mean): both systems' orders come back, the same up to a shift; a plain-coloured
    /// render gives none.
    #[test]
    fn a_ginghams_order_is_read_from_its_render() {
        use crate::draft::tests::centre_photo_of;
        let mut p = FabricParams::example_twill();
        p.warp.density = 70.0;
        p.weft.density = 64.0;
        p.weft.diffuse = p.warp.diffuse;
        p.weft.specular = p.warp.specular;
        let one_colour = p.clone();
        for y in [&mut p.warp, &mut p.weft] {
            y.set_colour_order(
                vec![YarnColour {
                    diffuse: [0.85, 0.85, 0.8],
                    specular: [0.3, 0.3, 0.3],
                }],
                &[(0, 4), (1, 3)],
            );
        }
        p.validate().unwrap();
        let (photo, ps) = centre_photo_of(&p, 1536, 1024);
        let reader = DraftReader::with_view(&photo, &ps, &one_colour, 8, 1, 60, 1024)
            .unwrap()
            .unwrap();
        let densities = [70.0, 64.0];
        let seen = reader.seen_yarns(densities).unwrap();
        for (a, y) in [&p.warp, &p.weft].into_iter().enumerate() {
            let r = read_order(&seen[a]).unwrap_or_else(|| panic!("system {a}: no order"));
            assert!(reads_as(&r, y), "system {a}: {:?}", r.sequence);
        }
        let (photo, ps) = centre_photo_of(&one_colour, 1536, 1024);
        let reader = DraftReader::with_view(&photo, &ps, &one_colour, 8, 1, 60, 1024)
            .unwrap()
            .unwrap();
        let seen = reader.seen_yarns(densities).unwrap();
        assert!(read_order(&seen[0]).is_none() && read_order(&seen[1]).is_none());
    }

    /// A warp order on a weft-faced satin, whose warps float on one cell in five (a blue
    /// 60 % stronger on every other run): read where each warp is on top it comes back, and
    /// the wefts (one colour) read none. Read over each warp's whole column, a warp showed
    /// a fifth of that contrast beside the wefts' mean, under the colours' least separation,
    /// and no order was read (docs/results.md, "yarn colour orders").
    #[test]
    fn an_order_on_the_hidden_yarns_is_read_where_they_float() {
        use crate::draft::tests::centre_photo_of;
        use fabric_model::params::PatternSpec;
        use fabric_model::pattern::BuiltinPattern;
        let mut p = FabricParams::example_twill();
        p.pattern = PatternSpec::Builtin(BuiltinPattern::Satin90);
        p.warp.density = 90.0;
        p.weft.density = 80.0;
        p.warp.diffuse = [0.5, 0.45, 0.4];
        p.weft.diffuse = [0.55, 0.5, 0.45];
        let one_colour = p.clone();
        p.warp.set_colour_order(
            vec![YarnColour {
                diffuse: [0.5, 0.45, 0.65],
                specular: p.warp.specular,
            }],
            &[(0, 5), (1, 4)],
        );
        p.validate().unwrap();
        let (photo, ps) = centre_photo_of(&p, 1536, 1024);
        let reader = DraftReader::with_view(&photo, &ps, &one_colour, 8, 1, 80, 1024)
            .unwrap()
            .unwrap();
        let seen = reader.seen_yarns([90.0, 80.0]).unwrap();
        let r = read_order(&seen[0]).expect("the warps' order");
        assert!(reads_as(&r, &p.warp), "{:?}", r.sequence);
        assert!(read_order(&seen[1]).is_none(), "{:?}", read_order(&seen[1]));
    }

    /// A yarn that returns no light (the fabric's edge in the view) is no colour: with it,
    /// farthest-point seeding gave it a cluster of its own at every K, which one yarn
    /// cannot keep, and a gingham read as one colour.
    #[test]
    fn a_dark_yarn_is_no_colour() {
        let gingham = |j: i64| {
            if j == -30 {
                [0.0; 3]
            } else if j.rem_euclid(8) < 5 {
                [0.1, 0.12, 0.4]
            } else {
                [0.8, 0.8, 0.75]
            }
        };
        let r = read_order(&yarns_of(gingham, 60, 0.04)).expect("the gingham's order");
        assert_eq!(r.sequence, vec![0, 0, 0, 0, 0, 1, 1, 1]);
    }

    /// From the stripes' colour halved, the solve gives it back, channel by channel, at the
    /// truth's geometry and ground colour.
    #[test]
    fn the_solve_gives_each_colour_its_albedos() {
        use crate::objective::LossSettings;
        let mut scene = fabric_model::Scene::default_cylinder();
        scene.camera.width = 256;
        scene.camera.height = 256;
        scene.image.exposure = 0.3;
        let ps = scene.prepare().unwrap();
        let mut t = FabricParams::example_twill();
        t.warp.density = 40.0;
        t.weft.density = 36.0;
        t.warp.set_colour_order(
            vec![YarnColour {
                diffuse: [0.85, 0.8, 0.2],
                specular: [0.6, 0.6, 0.3],
            }],
            &[(0, 6), (1, 6)],
        );
        t.validate().unwrap();
        let photo = crate::photo::rendered(&t, &ps);
        let settings = LossSettings {
            lf_size: 64,
            lf_spp: 16,
            crop_size: 64,
            crop_spp: 16,
            ..LossSettings::default()
        };
        let obj = Objective::new(&photo, &ps, settings, &t, 1).unwrap();
        let mut start = t.clone();
        start.warp.colours[0].diffuse = t.warp.colours[0].diffuse.map(|v| v * 0.5);
        start.warp.colours[0].specular = t.warp.colours[0].specular.map(|v| v * 0.5);
        let solved = solve_order_albedos(&obj, &start, 1.0).unwrap();
        assert_eq!(solved.warp.colour(0), t.warp.colour(0));
        for colour in 1..2 {
            let (a, b) = (solved.warp.colour(colour), t.warp.colour(colour));
            for c in 0..3 {
                assert!(
                    (a.0[c] / b.0[c] - 1.0).abs() < 0.05,
                    "colour {colour} channel {c}: {:?} against {:?}",
                    a.0,
                    b.0
                );
            }
        }
    }

    /// Orders compare up to a shift and a renumbering of the colours; one colour is one
    /// colour however it is written.
    #[test]
    fn orders_compare_up_to_a_shift() {
        let c = || YarnColour {
            diffuse: [0.5; 3],
            specular: [0.5; 3],
        };
        let with = |runs: &[(u32, u32)], colours: usize| {
            let mut y = FabricParams::example_twill().warp;
            y.set_colour_order(vec![c(); colours], runs);
            y
        };
        let a = with(&[(0, 3), (1, 2)], 1);
        assert!(same_order_up_to_shift(
            &a,
            &with(&[(1, 1), (0, 3), (1, 1)], 1)
        ));
        assert!(same_order_up_to_shift(&a, &with(&[(1, 3), (0, 2)], 1)));
        assert!(!same_order_up_to_shift(&a, &with(&[(0, 6), (1, 4)], 1)));
        assert!(!same_order_up_to_shift(
            &a,
            &with(&[(0, 2), (1, 3), (0, 1)], 1)
        ));
        let plain = FabricParams::example_twill().warp;
        assert!(same_order_up_to_shift(&plain, &with(&[(0, 4)], 0)));
        assert!(!same_order_up_to_shift(&plain, &a));
        let three = with(&[(0, 2), (1, 2), (2, 1)], 2);
        assert!(!same_order_up_to_shift(&three, &with(&[(0, 2), (1, 3)], 1)));
    }

    /// The box-constrained quadratic: the unconstrained minimum where it lies inside, the
    /// bound where it does not.
    #[test]
    fn the_box_descent_finds_the_constrained_minimum() {
        let h = vec![vec![2.0, 0.5], vec![0.5, 1.0]];
        let b = vec![1.0, 0.5];
        let mut a = vec![0.0, 0.0];
        box_quadratic_descent(&h, &b, &mut a, 0.0, &[1.0, 1.0]);
        // H a = b: a = (3/7, 2/7).
        assert!(
            (a[0] - 3.0 / 7.0).abs() < 1e-6 && (a[1] - 2.0 / 7.0).abs() < 1e-6,
            "{a:?}"
        );
        let b = vec![5.0, -1.0];
        let mut a = vec![0.5, 0.5];
        box_quadratic_descent(&h, &b, &mut a, 0.0, &[1.0, 1.0]);
        assert!((a[0] - 1.0).abs() < 1e-9 && a[1] == 0.0, "{a:?}");
    }
}
