//! Weave patterns from draft matrices (docs/model.md).
//!
//! A draft `P` has one row per weft and one column per warp; `P[k][j] = 1` when warp `j` lies
//! over weft `k`. The pattern repeats over the whole fabric. For every cell we precompute which
//! yarn is on top and where that cell sits inside its float (the maximal run of cells where the
//! same yarn stays on top), so that a lookup at any global cell is O(1).

use crate::error::ModelError;
use serde::{Deserialize, Serialize};

/// Which yarn system a yarn belongs to. Warp yarns run along the fabric's `t` axis, weft
/// yarns along `s`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum YarnKind {
    Warp,
    Weft,
}

impl YarnKind {
    pub const fn index(self) -> usize {
        match self {
            YarnKind::Warp => 0,
            YarnKind::Weft => 1,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            YarnKind::Warp => "warp",
            YarnKind::Weft => "weft",
        }
    }
    /// The other yarn system.
    pub const fn other(self) -> Self {
        match self {
            YarnKind::Warp => YarnKind::Weft,
            YarnKind::Weft => YarnKind::Warp,
        }
    }
}

/// The five built-in patterns of the paper's Table 2 (index = the paper's pattern number).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BuiltinPattern {
    Plain,
    Twill,
    Twill90,
    Satin,
    Satin90,
}

impl BuiltinPattern {
    pub const ALL: [BuiltinPattern; 5] = [
        BuiltinPattern::Plain,
        BuiltinPattern::Twill,
        BuiltinPattern::Twill90,
        BuiltinPattern::Satin,
        BuiltinPattern::Satin90,
    ];

    pub fn name(self) -> &'static str {
        match self {
            BuiltinPattern::Plain => "plain",
            BuiltinPattern::Twill => "twill",
            BuiltinPattern::Twill90 => "twill-90",
            BuiltinPattern::Satin => "satin",
            BuiltinPattern::Satin90 => "satin-90",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The draft matrix (rows = wefts, 1 = warp on top).
    pub fn draft(self) -> Vec<Vec<u8>> {
        match self {
            // 1/1 plain weave.
            BuiltinPattern::Plain => vec![vec![1, 0], vec![0, 1]],
            // 3/1 warp-faced twill (denim): each warp floats over 3 wefts, the diagonal
            // advances one warp per weft.
            BuiltinPattern::Twill => (0..4)
                .map(|k| (0..4).map(|j| u8::from((j + 4 - k) % 4 != 0)).collect())
                .collect(),
            // 5-end warp-faced satin with move 2: warp floats of 4, weft floats of 1,
            // interlacings never adjacent.
            BuiltinPattern::Satin => (0..5)
                .map(|k| (0..5).map(|j| u8::from(j != (2 * k) % 5)).collect())
                .collect(),
            BuiltinPattern::Twill90 => rotate_draft_90(&BuiltinPattern::Twill.draft()),
            BuiltinPattern::Satin90 => rotate_draft_90(&BuiltinPattern::Satin.draft()),
        }
    }
}

/// The draft of the fabric turned by 90° counter-clockwise in the (s, t) plane: old wefts
/// become the new warps and vice versa, so "warp on top" flips. A point (s, t) maps to
/// (s', t') = (−t, s); the new cell (j', k') is the old cell (j, k) = (k', −1 − j').
pub fn rotate_draft_90(draft: &[Vec<u8>]) -> Vec<Vec<u8>> {
    let h = draft.len(); // old wefts = new warps
    let w = draft[0].len(); // old warps = new wefts
    (0..w)
        .map(|k_new| {
            (0..h)
                .map(|j_new| {
                    let j_old = k_new;
                    let k_old = h - 1 - j_new;
                    1 - draft[k_old][j_old]
                })
                .collect()
        })
        .collect()
}

/// Whether `draft` is a valid draft: rectangular, non-empty, 0/1 entries, every yarn
/// interlacing ([`WeavePattern::from_draft`] accepts it).
pub fn is_valid_draft(draft: &[Vec<u8>]) -> bool {
    WeavePattern::from_draft(draft).is_ok()
}

/// The draft's smallest repeat: the smallest (warps, wefts) that divide its size and whose
/// tiling gives the same draft. A draft read from a photo is reduced to it, so that a twill
/// read over 8 ends is the 4-end twill it is.
pub fn smallest_repeat(draft: &[Vec<u8>]) -> Vec<Vec<u8>> {
    let h = draft.len();
    let w = draft.first().map_or(0, |r| r.len());
    let tiles =
        |pw: usize, ph: usize| (0..h).all(|k| (0..w).all(|j| draft[k][j] == draft[k % ph][j % pw]));
    let pw = (1..=w)
        .find(|&pw| w.is_multiple_of(pw) && tiles(pw, h))
        .unwrap_or(w);
    let ph = (1..=h)
        .find(|&ph| h.is_multiple_of(ph) && tiles(pw, ph))
        .unwrap_or(h);
    (0..ph).map(|k| draft[k][..pw].to_vec()).collect()
}

/// Whether two drafts describe the same fabric up to a translation: equal smallest repeats
/// after some cyclic shift (a photo fixes no origin of the lattice).
pub fn same_up_to_shift(a: &[Vec<u8>], b: &[Vec<u8>]) -> bool {
    let (a, b) = (smallest_repeat(a), smallest_repeat(b));
    let (h, w) = (a.len(), a.first().map_or(0, |r| r.len()));
    if h != b.len() || w != b.first().map_or(0, |r| r.len()) {
        return false;
    }
    (0..h).any(|dk| {
        (0..w).any(|dj| (0..h).all(|k| (0..w).all(|j| a[k][j] == b[(k + dk) % h][(j + dj) % w])))
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Cell {
    top: YarnKind,
    /// Cells between the start of this cell's float and this cell.
    run_offset: u32,
    /// Float length in cells.
    run_len: u32,
}

/// Where a fabric cell's top yarn sits: which yarn, which float, and where inside it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellInfo {
    pub top: YarnKind,
    /// Global yarn number (the warp column `j` or the weft row `k`).
    pub yarn: i64,
    /// Global index of the float's first cell along the yarn.
    pub float_start: i64,
    /// Float length in cells.
    pub float_len: u32,
}

impl CellInfo {
    /// A stable 64-bit key for this yarn segment over the whole fabric: (kind, yarn, float).
    pub fn segment_key(&self) -> u64 {
        let y = self.yarn as u64 & 0x7fff_ffff;
        let f = self.float_start as u64 & 0xffff_ffff;
        ((self.top.index() as u64) << 63) | (y << 32) | f
    }
}

/// A compiled weave pattern.
#[derive(Clone, Debug, PartialEq)]
pub struct WeavePattern {
    draft: Vec<Vec<u8>>,
    warps: usize,
    wefts: usize,
    cells: Vec<Cell>,
}

/// Largest draft repeat accepted (real dobby drafts stay well below this).
pub const MAX_DRAFT_SIZE: usize = 256;

impl WeavePattern {
    pub fn builtin(p: BuiltinPattern) -> Self {
        Self::from_draft(&p.draft()).expect("built-in drafts are valid")
    }

    /// Compile a draft; rejects empty or ragged drafts, entries other than 0/1, and yarns that
    /// never interlace (a warp over or under every weft would float forever).
    pub fn from_draft(draft: &[Vec<u8>]) -> Result<Self, ModelError> {
        let wefts = draft.len();
        if wefts == 0 || draft[0].is_empty() {
            return Err(ModelError::Draft("the draft is empty".into()));
        }
        let warps = draft[0].len();
        if wefts > MAX_DRAFT_SIZE || warps > MAX_DRAFT_SIZE {
            return Err(ModelError::Draft(format!(
                "the draft is {wefts}x{warps}; at most {MAX_DRAFT_SIZE}x{MAX_DRAFT_SIZE} is supported"
            )));
        }
        for (k, row) in draft.iter().enumerate() {
            if row.len() != warps {
                return Err(ModelError::Draft(format!(
                    "the draft is ragged: row {k} has {} entries, row 0 has {warps}",
                    row.len()
                )));
            }
            if let Some(v) = row.iter().find(|&&v| v > 1) {
                return Err(ModelError::Draft(format!(
                    "the draft has entry {v} in row {k}; entries are 0 or 1"
                )));
            }
        }
        let at = |j: usize, k: usize| draft[k % wefts][j % warps];
        for j in 0..warps {
            let ones = (0..wefts).filter(|&k| at(j, k) == 1).count();
            if ones == 0 || ones == wefts {
                return Err(ModelError::Draft(format!(
                    "warp {j} of the draft never interlaces"
                )));
            }
        }
        for (k, row) in draft.iter().enumerate() {
            let ones = row.iter().filter(|&&v| v == 1).count();
            if ones == 0 || ones == warps {
                return Err(ModelError::Draft(format!(
                    "weft {k} of the draft never interlaces"
                )));
            }
        }

        let mut cells = vec![
            Cell {
                top: YarnKind::Warp,
                run_offset: 0,
                run_len: 0
            };
            warps * wefts
        ];
        // Warp floats: runs of 1 down each column (cyclic); a 0 exists, start after one.
        for j in 0..warps {
            let start = (0..wefts).find(|&k| at(j, k) == 0).unwrap() + 1;
            let mut k = 0;
            while k < wefts {
                let r0 = start + k;
                if at(j, r0) == 1 {
                    let len = (0..wefts).take_while(|&l| at(j, r0 + l) == 1).count();
                    for l in 0..len {
                        cells[((r0 + l) % wefts) * warps + j] = Cell {
                            top: YarnKind::Warp,
                            run_offset: l as u32,
                            run_len: len as u32,
                        };
                    }
                    k += len;
                } else {
                    k += 1;
                }
            }
        }
        // Weft floats: runs of 0 along each row (cyclic).
        for k in 0..wefts {
            let start = (0..warps).find(|&j| at(j, k) == 1).unwrap() + 1;
            let mut i = 0;
            while i < warps {
                let c0 = start + i;
                if at(c0, k) == 0 {
                    let len = (0..warps).take_while(|&l| at(c0 + l, k) == 0).count();
                    for l in 0..len {
                        cells[k * warps + (c0 + l) % warps] = Cell {
                            top: YarnKind::Weft,
                            run_offset: l as u32,
                            run_len: len as u32,
                        };
                    }
                    i += len;
                } else {
                    i += 1;
                }
            }
        }
        Ok(Self {
            draft: draft.to_vec(),
            warps,
            wefts,
            cells,
        })
    }

    pub fn draft(&self) -> &[Vec<u8>] {
        &self.draft
    }
    /// Warps (columns) in one repeat.
    pub fn warps(&self) -> usize {
        self.warps
    }
    /// Wefts (rows) in one repeat.
    pub fn wefts(&self) -> usize {
        self.wefts
    }

    /// The top yarn at global cell (j, k): warp column `j` (along s), weft row `k` (along t).
    #[inline]
    pub fn cell(&self, j: i64, k: i64) -> CellInfo {
        let jm = j.rem_euclid(self.warps as i64) as usize;
        let km = k.rem_euclid(self.wefts as i64) as usize;
        let c = self.cells[km * self.warps + jm];
        match c.top {
            YarnKind::Warp => CellInfo {
                top: YarnKind::Warp,
                yarn: j,
                float_start: k - c.run_offset as i64,
                float_len: c.run_len,
            },
            YarnKind::Weft => CellInfo {
                top: YarnKind::Weft,
                yarn: k,
                float_start: j - c.run_offset as i64,
                float_len: c.run_len,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn float_lengths(p: &WeavePattern, kind: YarnKind) -> Vec<u32> {
        let mut v: Vec<u32> = (0..p.wefts() as i64)
            .flat_map(|k| (0..p.warps() as i64).map(move |j| (j, k)))
            .map(|(j, k)| p.cell(j, k))
            .filter(|c| c.top == kind)
            .map(|c| c.float_len)
            .collect();
        v.sort();
        v.dedup();
        v
    }

    #[test]
    fn plain_alternates() {
        let p = WeavePattern::builtin(BuiltinPattern::Plain);
        assert_eq!(p.cell(0, 0).top, YarnKind::Warp);
        assert_eq!(p.cell(1, 0).top, YarnKind::Weft);
        assert_eq!(p.cell(0, 1).top, YarnKind::Weft);
        assert_eq!(p.cell(1, 1).top, YarnKind::Warp);
        assert_eq!(p.cell(-1, 0).top, YarnKind::Weft);
        assert_eq!(p.cell(-2, -2).top, YarnKind::Warp);
        assert_eq!(float_lengths(&p, YarnKind::Warp), vec![1]);
        assert_eq!(float_lengths(&p, YarnKind::Weft), vec![1]);
    }

    #[test]
    fn twill_floats_and_diagonal() {
        let p = WeavePattern::builtin(BuiltinPattern::Twill);
        assert_eq!((p.warps(), p.wefts()), (4, 4));
        assert_eq!(float_lengths(&p, YarnKind::Warp), vec![3]);
        assert_eq!(float_lengths(&p, YarnKind::Weft), vec![1]);
        // The interlacing point moves one warp per weft: a diagonal.
        for k in 0..8i64 {
            assert_eq!(p.cell(k, k).top, YarnKind::Weft, "k={k}");
            assert_eq!(p.cell(k + 1, k).top, YarnKind::Warp);
        }
        // Warp 1 is over wefts 2, 3, 4(=0): its float starting at row 2 covers row 4.
        let c = p.cell(1, 4);
        assert_eq!(
            (c.top, c.yarn, c.float_start, c.float_len),
            (YarnKind::Warp, 1, 2, 3)
        );
    }

    #[test]
    fn satin_floats_never_touch() {
        let p = WeavePattern::builtin(BuiltinPattern::Satin);
        assert_eq!(float_lengths(&p, YarnKind::Warp), vec![4]);
        assert_eq!(float_lengths(&p, YarnKind::Weft), vec![1]);
        // Each weft is on top exactly once per row and per column of the repeat.
        for k in 0..5 {
            let n = (0..5)
                .filter(|&j| p.cell(j, k).top == YarnKind::Weft)
                .count();
            assert_eq!(n, 1);
            let m = (0..5)
                .filter(|&kk| p.cell(k, kk).top == YarnKind::Weft)
                .count();
            assert_eq!(m, 1);
        }
        // Interlacings of neighbouring wefts are two warps apart (move 2): not a twill line.
        for k in 0..5i64 {
            let j0 = (0..5)
                .find(|&j| p.cell(j, k).top == YarnKind::Weft)
                .unwrap();
            let j1 = (0..5)
                .find(|&j| p.cell(j, k + 1).top == YarnKind::Weft)
                .unwrap();
            assert_eq!((j1 - j0).rem_euclid(5), 2);
        }
    }

    #[test]
    fn rotated_variants_are_exact_rotations() {
        for (base, rot) in [
            (BuiltinPattern::Twill, BuiltinPattern::Twill90),
            (BuiltinPattern::Satin, BuiltinPattern::Satin90),
        ] {
            let a = WeavePattern::builtin(base);
            let b = WeavePattern::builtin(rot);
            assert_eq!((a.warps(), a.wefts()), (b.wefts(), b.warps()));
            // Cell (j, k) of the original sits at (j', k') = (−1 − k, j) after rotation,
            // with warp and weft swapped; floats keep their length.
            for k in -6..6i64 {
                for j in -6..6i64 {
                    let ca = a.cell(j, k);
                    let cb = b.cell(-1 - k, j);
                    assert_ne!(ca.top, cb.top, "j={j} k={k}");
                    assert_eq!(ca.float_len, cb.float_len);
                }
            }
            assert_eq!(
                float_lengths(&a, YarnKind::Warp),
                float_lengths(&b, YarnKind::Weft)
            );
        }
    }

    #[test]
    fn segments_have_distinct_keys() {
        let p = WeavePattern::builtin(BuiltinPattern::Twill);
        let mut keys = std::collections::HashMap::new();
        for k in -8..8i64 {
            for j in -8..8i64 {
                let c = p.cell(j, k);
                let key = c.segment_key();
                // Cells of one float share a key; different floats never do.
                if let Some(prev) = keys.insert(key, (c.top, c.yarn, c.float_start)) {
                    assert_eq!(prev, (c.top, c.yarn, c.float_start));
                }
            }
        }
    }

    #[test]
    fn smallest_repeats_and_shifts() {
        let twill = BuiltinPattern::Twill.draft();
        // The twill written out over 8 x 8 is the 4 x 4 twill.
        let big: Vec<Vec<u8>> = (0..8)
            .map(|k| (0..8).map(|j| twill[k % 4][j % 4]).collect())
            .collect();
        assert_eq!(smallest_repeat(&big), twill);
        // A repeat of 4 warps by 2 wefts (two rows of the 4 x 2 tile).
        let tile = vec![vec![1, 1, 0, 0], vec![0, 0, 1, 1]];
        let wide: Vec<Vec<u8>> = (0..4).map(|k| tile[k % 2].repeat(2)).collect();
        assert_eq!(smallest_repeat(&wide), tile);
        // Every cyclic shift of the satin is the satin; its 90° turn and the twill are not.
        let satin = BuiltinPattern::Satin.draft();
        for dk in 0..5 {
            for dj in 0..5 {
                let shifted: Vec<Vec<u8>> = (0..5)
                    .map(|k| (0..5).map(|j| satin[(k + dk) % 5][(j + dj) % 5]).collect())
                    .collect();
                assert!(same_up_to_shift(&satin, &shifted));
            }
        }
        assert!(!same_up_to_shift(&satin, &BuiltinPattern::Satin90.draft()));
        assert!(!same_up_to_shift(&twill, &BuiltinPattern::Twill90.draft()));
        assert!(same_up_to_shift(&twill, &big));
        assert!(!same_up_to_shift(&twill, &BuiltinPattern::Plain.draft()));
    }

    #[test]
    fn bad_drafts_are_refused() {
        assert!(WeavePattern::from_draft(&[]).is_err());
        assert!(WeavePattern::from_draft(&[vec![]]).is_err());
        assert!(WeavePattern::from_draft(&[vec![1, 0], vec![0]])
            .unwrap_err()
            .to_string()
            .contains("ragged"));
        assert!(WeavePattern::from_draft(&[vec![1, 2], vec![0, 1]]).is_err());
        // Warp 0 is over both wefts: it never interlaces.
        let e = WeavePattern::from_draft(&[vec![1, 0], vec![1, 1]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("never interlaces"), "{e}");
        assert!(WeavePattern::from_draft(&[vec![1, 1], vec![0, 0]]).is_err());
        assert!(WeavePattern::from_draft(&[vec![1, 0, 0], vec![0, 1, 1], vec![0, 1, 0]]).is_ok());
    }
}
