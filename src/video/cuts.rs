//! Shot cuts: where an edited video jumps from one shot to another.
//!
//! Odometry across a cut would fit one camera motion to two unrelated views and invent a jump
//! (a flight of stairs, a spin). Each sampled frame is compared with the one before on a small
//! grey thumbnail, after the best sideways/vertical alignment of the two, so that a pan or a
//! fast turn (the view slides) scores low while a new shot (nothing lines up) scores high; the
//! colour histograms are compared too, since buildings (and synthetic tours) reuse their grey
//! textures across shots while the colours change. The threshold adapts to the video: a score
//! counts as a cut only when it is well above the recent typical score, so that a shaky or
//! fast-moving video does not cut itself to pieces while a calm one still catches a cut. Two
//! shots of the same room in the same light may not be told apart: the cut then goes unseen.

use std::collections::VecDeque;

/// Thumbnail width in pixels (the height follows the frame's aspect).
const THUMB_W: usize = 64;
/// Histogram bins per colour channel.
const BINS: usize = 4;

/// A frame reduced to what the detector compares.
#[derive(Debug, Clone)]
struct Thumb {
    w: usize,
    h: usize,
    /// Grey levels (0–255), their mean subtracted (an exposure change is no cut).
    grey: Vec<f32>,
    /// Colour histogram, summing to one.
    hist: Vec<f32>,
}

impl Thumb {
    fn new(rgb: &[u8], width: u32, height: u32) -> Option<Thumb> {
        let (fw, fh) = (width as usize, height as usize);
        if fw == 0 || fh == 0 || rgb.len() != 3 * fw * fh {
            return None;
        }
        let w = THUMB_W.min(fw);
        let h = ((fh * w) / fw).clamp(1, fh);
        // Area averaging: every frame pixel goes to the thumbnail pixel it falls in.
        let mut sum = vec![0f32; w * h];
        let mut count = vec![0f32; w * h];
        let mut hist = vec![0f32; BINS * BINS * BINS];
        // Every frame is reduced, so the divisions are taken out of the per-pixel loop.
        let column: Vec<usize> = (0..fw).map(|x| x * w / fw).collect();
        let bin: [usize; 256] = std::array::from_fn(|v| v * BINS / 256);
        for (y, row) in rgb.chunks_exact(3 * fw).enumerate() {
            let ty = y * h / fh;
            for (p, &tx) in row.chunks_exact(3).zip(&column) {
                let g = 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
                let i = ty * w + tx;
                sum[i] += g;
                count[i] += 1.0;
                let colour = (bin[p[0] as usize] * BINS + bin[p[1] as usize]) * BINS;
                hist[colour + bin[p[2] as usize]] += 1.0;
            }
        }
        let mut grey: Vec<f32> = sum
            .iter()
            .zip(&count)
            .map(|(s, c)| s / c.max(1.0))
            .collect();
        let mean = grey.iter().sum::<f32>() / grey.len() as f32;
        grey.iter_mut().for_each(|g| *g -= mean);
        let n = (fw * fh) as f32;
        hist.iter_mut().for_each(|b| *b /= n);
        Some(Thumb { w, h, grey, hist })
    }

    /// The mean absolute grey difference to `o` at the best shift of `o` by up to a quarter of
    /// the width sideways and a sixth of the height vertically (at least half the thumbnail
    /// overlapping).
    fn aligned_difference(&self, o: &Thumb) -> f32 {
        if (self.w, self.h) != (o.w, o.h) {
            return f32::INFINITY;
        }
        let (w, h) = (self.w as i64, self.h as i64);
        let (sx, sy) = (w / 4, h / 6);
        let mut best = f32::INFINITY;
        for dy in -sy..=sy {
            for dx in -sx..=sx {
                let (mut total, mut n) = (0f32, 0u32);
                for y in 0.max(-dy)..h.min(h - dy) {
                    let (ra, rb) = ((y * w) as usize, ((y + dy) * w) as usize);
                    for x in 0.max(-dx)..w.min(w - dx) {
                        total +=
                            (self.grey[ra + x as usize] - o.grey[rb + (x + dx) as usize]).abs();
                        n += 1;
                    }
                }
                if n as i64 * 2 >= w * h {
                    best = best.min(total / n as f32);
                }
            }
        }
        best
    }

    /// Half the L1 distance of the colour histograms: 0 (the same colours) to 1 (none shared).
    fn histogram_distance(&self, o: &Thumb) -> f32 {
        0.5 * self
            .hist
            .iter()
            .zip(&o.hist)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
    }
}

/// How one frame compares with the previous one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Change {
    /// Mean grey difference (0–255) after the best alignment.
    pub difference: f32,
    /// Colour histogram distance, 0–1.
    pub colours: f32,
    /// Whether this frame begins a new shot.
    pub cut: bool,
}

/// Finds shot cuts in a stream of frames, one frame at a time.
#[derive(Debug, Clone, Default)]
pub struct CutDetector {
    previous: Option<Thumb>,
    /// The latest scores that were not cuts.
    recent: VecDeque<f32>,
}

/// Scores kept for the adaptive threshold.
const HISTORY: usize = 30;
/// Scores after which the video's pace is taken as known.
const PACED: usize = 3;
/// How far above the recent typical (median) aligned difference a cut's is, at least.
const RATIO: f32 = 2.5;
/// A cut by colour: the colours change at least this much (histogram distance), and the
/// aligned difference is at least `MIN_DIFFERENCE` grey levels (and `RATIO` times the usual).
/// Synthetic tours, and real buildings, reuse their textures, so grey structure alone can look
/// alike across a cut while the colours do not.
const CUT_COLOURS: f32 = 0.35;
const MIN_DIFFERENCE: f32 = 6.0;
/// A cut by picture: nothing lines up (this many grey levels, and 4 × the usual) and the
/// colours change somewhat.
const CUT_DIFFERENCE: f32 = 14.0;
const SOME_COLOURS: f32 = 0.2;
/// A cut whatever the colours: nothing lines up at all.
const HUGE_DIFFERENCE: f32 = 35.0;

impl CutDetector {
    /// A detector that has seen no frame yet.
    pub fn new() -> CutDetector {
        CutDetector::default()
    }

    /// Forgets the frames seen (the next one starts afresh, as after a seek).
    pub fn reset(&mut self) {
        *self = CutDetector::default();
    }

    /// Takes the next frame (RGB, `width`×`height`): how it differs from the previous one, and
    /// whether it begins a new shot. The first frame (or one of a malformed size) is no cut.
    pub fn push(&mut self, rgb: &[u8], width: u32, height: u32) -> Change {
        let none = Change {
            difference: 0.0,
            colours: 0.0,
            cut: false,
        };
        let Some(thumb) = Thumb::new(rgb, width, height) else {
            return none;
        };
        let Some(prev) = self.previous.replace(thumb.clone()) else {
            return none;
        };
        let difference = prev.aligned_difference(&thumb);
        let colours = prev.histogram_distance(&thumb);
        let typical = median(&self.recent);
        let above = |floor: f32, ratio: f32| difference >= floor && difference >= ratio * typical;
        // The first scores of a video or a shot do not yet say how fast it moves: a walk
        // sampled at 2 fps (CUT3R's home tours) lines up no better than two shots do, so until
        // a few are known a cut must change the colours too.
        let paced = self.recent.len() >= PACED;
        let cut = (above(MIN_DIFFERENCE, RATIO) && colours >= CUT_COLOURS)
            || (above(CUT_DIFFERENCE, 4.0) && colours >= SOME_COLOURS)
            || (above(HUGE_DIFFERENCE, 4.0) && (paced || colours >= SOME_COLOURS));
        if cut {
            // The new shot's own pace is learnt afresh.
            self.recent.clear();
        } else {
            if self.recent.len() == HISTORY {
                self.recent.pop_front();
            }
            self.recent.push_back(difference);
        }
        Change {
            difference,
            colours,
            cut,
        }
    }
}

fn median(v: &VecDeque<f32>) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s: Vec<f32> = v.iter().copied().collect();
    s.sort_by(f32::total_cmp);
    s[s.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 160×120 frame of smooth blobs seeded by `seed`, seen shifted `dx` pixels sideways.
    fn frame(seed: u32, dx: i64) -> Vec<u8> {
        let (w, h) = (160i64, 120i64);
        let mut rgb = Vec::with_capacity((3 * w * h) as usize);
        let s = seed as f64;
        for y in 0..h {
            for x in 0..w {
                let u = (x + dx) as f64 / 17.0;
                let v = y as f64 / 13.0;
                let a = ((u + s).sin() * (v * 1.3 + 2.0 * s).cos() * 0.5 + 0.5) * 255.0;
                let b = ((u * 0.7 - s).cos() * (v + s).sin() * 0.5 + 0.5) * 255.0;
                rgb.extend([a as u8, b as u8, ((a + b) / 2.0) as u8]);
            }
        }
        rgb
    }

    #[test]
    fn a_pan_is_no_cut_and_a_new_scene_is() {
        let mut d = CutDetector::new();
        let mut cuts = Vec::new();
        // A steady pan of 6 px per frame, then a fast one of 30 px (a fifth of the width).
        let mut x = 0;
        for k in 0..20 {
            x += if k < 12 { 6 } else { 30 };
            if d.push(&frame(1, x), 160, 120).cut {
                cuts.push(k);
            }
        }
        assert!(cuts.is_empty(), "{cuts:?}");
        // Another scene, in other colours (the blue of the first one's red, inverted).
        let other = |dx| -> Vec<u8> {
            let f = frame(7, dx);
            f.chunks(3)
                .flat_map(|p| [255 - p[2], p[0], 255 - p[1]])
                .collect()
        };
        assert!(d.push(&other(0), 160, 120).cut);
        // And on from there.
        assert!(!d.push(&other(5), 160, 120).cut);
    }

    #[test]
    fn a_fast_walk_is_no_cut_before_its_pace_is_known_and_a_new_shot_is_after() {
        // 10-px blocks of scattered greys, seen shifted `dx` pixels sideways.
        let blocks = |dx: i64| -> Vec<u8> {
            let mut rgb = Vec::with_capacity(3 * 160 * 120);
            for y in 0..120i64 {
                for x in 0..160i64 {
                    let (bx, by) = ((x + dx).div_euclid(10), y / 10);
                    let v = ((bx * 73 + by * 151 + bx * by * 29).rem_euclid(256)) as u8;
                    rgb.extend([v, v, v]);
                }
            }
            rgb
        };
        // A view that nothing lines up with, in exactly the same colours: the first one turned
        // upside down and back to front (as a sparse, fast walk changes the view of one room).
        let turned: Vec<u8> = blocks(0).chunks(3).rev().flatten().copied().collect();
        let mut d = CutDetector::new();
        d.push(&blocks(0), 160, 120);
        d.push(&blocks(1), 160, 120);
        let change = d.push(&turned, 160, 120);
        assert!(change.difference >= HUGE_DIFFERENCE && change.colours < SOME_COLOURS, "{change:?}");
        assert!(!change.cut, "one earlier score does not tell a fast walk from a new shot");
        // The same change after a calm stretch is a cut.
        let mut d = CutDetector::new();
        for dx in 0..6 {
            d.push(&blocks(dx), 160, 120);
        }
        assert!(d.push(&turned, 160, 120).cut);
    }

    #[test]
    fn malformed_frames_are_no_cut() {
        let mut d = CutDetector::new();
        assert!(!d.push(&[0; 5], 160, 120).cut);
        assert!(!d.push(&frame(1, 0), 160, 120).cut);
        assert!(!d.push(&[], 0, 0).cut);
    }
}
