//! Random primitive weave drafts, for renders that test reading a draft from a photo
//! (docs/fit.md §5c): random interlacings and the structured families real fabrics show
//! (twills of any repeat, herringbones, basket weaves, satins).
//!
//! Every draft returned is valid (each yarn interlaces) and primitive (its smallest repeat
//! is itself), at most `max` × `max`.

use crate::rng::Rng;
use fabric_model::pattern::{is_valid_draft, smallest_repeat};

/// Smallest and largest repeat drawn.
pub const MIN_DRAFT_SIZE: usize = 2;

/// A random primitive draft of at most `max` × `max` (`max` ≥ 2), from `rng`.
pub fn random_draft(rng: &mut Rng, max: usize) -> Vec<Vec<u8>> {
    let max = max.max(MIN_DRAFT_SIZE);
    loop {
        let d = match rng.below(5) {
            0 | 1 => random_bits(rng, max),
            2 => twill(rng, max),
            3 => herringbone(rng, max),
            _ => basket_or_satin(rng, max),
        };
        if is_valid_draft(&d) && smallest_repeat(&d) == d {
            return d;
        }
    }
}

fn size(rng: &mut Rng, max: usize) -> usize {
    MIN_DRAFT_SIZE + rng.below(max - MIN_DRAFT_SIZE + 1)
}

/// Independent interlacings: any draft at all.
fn random_bits(rng: &mut Rng, max: usize) -> Vec<Vec<u8>> {
    let (w, h) = (size(rng, max), size(rng, max));
    (0..h)
        .map(|_| (0..w).map(|_| u8::from(rng.uniform() < 0.5)).collect())
        .collect()
}

/// One random row of `n` ends, moved one end per pick: a twill (n ≥ 3) of any float mix.
fn twill_rows(rng: &mut Rng, n: usize) -> Vec<u8> {
    (0..n).map(|_| u8::from(rng.uniform() < 0.5)).collect()
}

fn twill(rng: &mut Rng, max: usize) -> Vec<Vec<u8>> {
    let n = size(rng, max).max(3);
    let row = twill_rows(rng, n);
    (0..n)
        .map(|k| (0..n).map(|j| row[(j + n - k) % n]).collect())
        .collect()
}

/// A twill whose diagonal reverses every `m` ends: the herringbone (width 2m).
fn herringbone(rng: &mut Rng, max: usize) -> Vec<Vec<u8>> {
    let m = 2 + rng.below((max / 2).max(2) - 1);
    let n = size(rng, max).max(3);
    let row = twill_rows(rng, n);
    (0..n)
        .map(|k| {
            (0..2 * m)
                .map(|j| {
                    let jj = if j < m { j } else { 2 * m - 1 - j };
                    row[(jj + k) % n]
                })
                .collect()
        })
        .collect()
}

/// Plain weave in blocks of b × b (a basket), or an n-end satin of move m.
fn basket_or_satin(rng: &mut Rng, max: usize) -> Vec<Vec<u8>> {
    if rng.uniform() < 0.5 {
        let b = 2 + rng.below((max / 2).max(2) - 1);
        (0..2 * b)
            .map(|k| {
                (0..2 * b)
                    .map(|j| u8::from((j / b + k / b).is_multiple_of(2)))
                    .collect()
            })
            .collect()
    } else {
        let n = size(rng, max).max(5);
        let m = 2 + rng.below(n - 3);
        let warp_faced = rng.uniform() < 0.5;
        (0..n)
            .map(|k| {
                (0..n)
                    .map(|j| u8::from((j == (m * k) % n) != warp_faced))
                    .collect()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fabric_model::WeavePattern;

    #[test]
    fn drafts_are_valid_primitive_and_varied() {
        let mut rng = Rng::new(7);
        let mut sizes = std::collections::BTreeSet::new();
        for _ in 0..300 {
            let d = random_draft(&mut rng, 8);
            let (h, w) = (d.len(), d[0].len());
            assert!((2..=8).contains(&h) && (2..=8).contains(&w), "{h}x{w}");
            assert!(WeavePattern::from_draft(&d).is_ok());
            assert_eq!(smallest_repeat(&d), d);
            sizes.insert((w, h));
        }
        // Most sizes up to 8 x 8 occur.
        assert!(sizes.len() > 30, "{} sizes", sizes.len());
        // The same seed gives the same drafts.
        let a = random_draft(&mut Rng::new(3), 6);
        let b = random_draft(&mut Rng::new(3), 6);
        assert_eq!(a, b);
    }
}
