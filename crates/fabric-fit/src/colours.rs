//! The yarn colours a photo shows: two clusters of the centre crop's pixels (k-means, k = 2,
//! in linear RGB), as starting colours for the warp and the weft.
//!
//! FabricNet's colour estimate of a fabric whose warp and weft differ is often a blend of the
//! two, and from a blend the refinement falls into a trap where one channel's contrast is
//! carried by the specular term of the wrong yarn (measured on the held-out set: a green
//! channel swapped between warp and weft, the loss 10× the truth's). The clusters put the
//! contrast where the photo has it; the fit tries both assignments and keeps what the loss
//! prefers (`fit::colour_starts`).

/// Two cluster centres (the brighter first) and the share of pixels in the first, or `None`
/// when the crop has fewer than two distinct colours.
pub fn two_colours(pixels: &[[f64; 3]]) -> Option<([f64; 3], [f64; 3], f64)> {
    if pixels.len() < 2 {
        return None;
    }
    let n = pixels.len() as f64;
    let mean = pixels
        .iter()
        .fold([0.0; 3], |m, p| add(m, scale(*p, 1.0 / n)));
    // Start from the extremes along the direction of largest spread (power iteration on the
    // colour covariance).
    let mut cov = [[0.0; 3]; 3];
    for p in pixels {
        let d = sub(*p, mean);
        for i in 0..3 {
            for j in 0..3 {
                cov[i][j] += d[i] * d[j] / n;
            }
        }
    }
    let mut axis = [1.0, 1.0, 1.0];
    for _ in 0..30 {
        let v = [0, 1, 2].map(|i| (0..3).map(|j| cov[i][j] * axis[j]).sum::<f64>());
        let len = dot(v, v).sqrt();
        if len <= 1e-300 {
            return None;
        }
        axis = scale(v, 1.0 / len);
    }
    let proj: Vec<f64> = pixels.iter().map(|p| dot(sub(*p, mean), axis)).collect();
    let (lo, hi) = proj
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    if hi - lo <= 1e-9 * (1.0 + dot(mean, mean).sqrt()) {
        return None;
    }
    let mut c = [add(mean, scale(axis, hi)), add(mean, scale(axis, lo))];
    let mut share = 0.5;
    for _ in 0..20 {
        let mut sums = [[0.0; 3]; 2];
        let mut counts = [0usize; 2];
        for p in pixels {
            let k = (dist2(*p, c[1]) < dist2(*p, c[0])) as usize;
            sums[k] = add(sums[k], *p);
            counts[k] += 1;
        }
        if counts.contains(&0) {
            return None;
        }
        let next = [0, 1].map(|k| scale(sums[k], 1.0 / counts[k] as f64));
        share = counts[0] as f64 / n;
        let moved = dist2(next[0], c[0]) + dist2(next[1], c[1]);
        c = next;
        if moved < 1e-18 {
            break;
        }
    }
    if c[1].iter().sum::<f64>() > c[0].iter().sum::<f64>() {
        c.swap(0, 1);
        share = 1.0 - share;
    }
    Some((c[0], c[1], share))
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = sub(a, b);
    dot(d, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_two_yarn_colours_and_their_shares() {
        // 70 % magenta, 30 % pale green, with a little noise.
        let mut px = Vec::new();
        for i in 0..1000 {
            let e = ((i * 37 % 11) as f64 - 5.0) * 0.002;
            if i % 10 < 7 {
                px.push([0.8 + e, 0.05 - e, 0.7 + e]);
            } else {
                px.push([0.6 - e, 0.9 + e, 0.6]);
            }
        }
        let (a, b, share) = two_colours(&px).unwrap();
        // The brighter first: green (2.1) over magenta (1.55).
        assert!(
            (a[1] - 0.9).abs() < 0.01 && (b[1] - 0.05).abs() < 0.01,
            "{a:?} {b:?}"
        );
        assert!((share - 0.3).abs() < 1e-9, "{share}");
        assert!(two_colours(&vec![[0.3, 0.3, 0.3]; 50]).is_none());
    }
}
