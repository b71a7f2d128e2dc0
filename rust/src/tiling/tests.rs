use super::*;
use crate::BevlocError;
use std::f64::consts::FRAC_PI_2;

/// f(u, v) = 2u - 3v + 0.5c + 100: bilinear interpolation reproduces it exactly.
fn ramp(h: usize, w: usize, c: usize) -> Vec<f32> {
    let mut d = Vec::with_capacity(h * w * c);
    for v in 0..h {
        for u in 0..w {
            for k in 0..c {
                d.push(2.0 * u as f32 - 3.0 * v as f32 + 0.5 * k as f32 + 100.0);
            }
        }
    }
    d
}

#[test]
fn ramp_is_reproduced_at_any_yaw_and_scale() {
    let (h, w, c) = (40, 50, 2);
    let data = ramp(h, w, c);
    let img = ImageView::new(&data, h, w, c).unwrap();
    let centers = [[25.3, 19.7], [24.0, 20.0], [26.1, 18.2]];
    let yaws = [0.3, -2.0, 3.1];
    let (s, scale) = (9, 1.7);
    let out = extract_chips(&img, &centers, &yaws, s, scale).unwrap();
    assert_eq!((out.batch, out.size, out.channels), (3, s, c));
    for b in 0..3 {
        let (sin, cos) = yaws[b].sin_cos();
        for i in 0..s {
            for j in 0..s {
                let x = (i as f64 + 0.5 - s as f64 / 2.0) * scale;
                let y = (j as f64 + 0.5 - s as f64 / 2.0) * scale;
                let u = centers[b][0] + cos * x - sin * y;
                let v = centers[b][1] - (sin * x + cos * y);
                assert!(out.valid[(b * s + i) * s + j]);
                for k in 0..c {
                    let want = 2.0 * u - 3.0 * v + 0.5 * k as f64 + 100.0;
                    let got = out.data[((b * s + i) * s + j) * c + k] as f64;
                    assert!((got - want).abs() < 1e-3, "b{b} i{i} j{j} k{k}: {got} vs {want}");
                }
            }
        }
    }
}

/// A bright pixel 3 px east and 3 px north of the centre, seen from several headings.
#[test]
fn orientation_follows_the_bev_layout() {
    let (h, w) = (21, 21);
    let mut data = vec![0u8; h * w];
    data[7 * w + 13] = 255; // u = 13 (east of 10), v = 7 (north of 10)
    let img = ImageView::new(&data, h, w, 1).unwrap();
    let s = 21; // odd: chip samples fall on pixel centres
    let peak = |yaw: f64| {
        let out = extract_chips(&img, &[[10.0, 10.0]], &[yaw], s, 1.0).unwrap();
        let k = out.data.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap().0;
        assert!((out.data[k] - 255.0).abs() < 1e-3);
        (k / s, k % s)
    };
    // i = forward, j = left; centre index 10.
    assert_eq!(peak(0.0), (13, 13)); // facing east: blob ahead and to the left (north)
    assert_eq!(peak(FRAC_PI_2), (13, 7)); // facing north: ahead, to the right (east)
    assert_eq!(peak(std::f64::consts::PI), (7, 7)); // facing west: behind, to the right
    assert_eq!(peak(-FRAC_PI_2), (7, 13)); // facing south: behind, to the left
}

#[test]
fn footprint_off_the_image_is_zero_and_invalid() {
    let (h, w) = (5, 7);
    let data = vec![9.0f32; h * w];
    let img = ImageView::new(&data, h, w, 1).unwrap();
    let eps = 1e-9;
    let centers = [[6.0, 4.0], [6.0 + eps, 2.0], [-eps, 2.0], [0.0, 0.0], [3.0, -eps], [3.0, 4.0 + eps]];
    let out = extract_chips(&img, &centers, &[0.0; 6], 1, 1.0).unwrap();
    assert_eq!(out.valid, vec![true, false, false, true, false, false]);
    assert_eq!(out.data, vec![9.0, 0.0, 0.0, 9.0, 0.0, 0.0]);
    // A chip half off the map: only the samples inside are valid (u = i - 1.5, v = 3.5 - j).
    let out = extract_chips(&img, &[[0.0, 2.0]], &[0.0], 4, 1.0).unwrap();
    for i in 0..4 {
        for j in 0..4 {
            let (u, v) = (i as f64 - 1.5, 3.5 - j as f64);
            assert_eq!(out.valid[i * 4 + j], (0.0..=6.0).contains(&u) && (0.0..=4.0).contains(&v), "i{i} j{j}");
        }
    }
    // Far away: everything invalid, nothing read.
    let out = extract_chips(&img, &[[1e12, -1e12]], &[0.4], 8, 3.0).unwrap();
    assert!(out.valid.iter().all(|v| !v) && out.data.iter().all(|&x| x == 0.0));
}

#[test]
fn u8_and_f32_paths_agree_and_one_pixel_images_work() {
    let (h, w, c) = (16, 12, 3);
    let bytes: Vec<u8> = (0..h * w * c).map(|k| ((k * 37) % 251) as u8).collect();
    let floats: Vec<f32> = bytes.iter().map(|&b| b as f32).collect();
    let a = extract_chips(&ImageView::new(&bytes, h, w, c).unwrap(), &[[5.5, 7.2]], &[0.7], 6, 0.8).unwrap();
    let b = extract_chips(&ImageView::new(&floats, h, w, c).unwrap(), &[[5.5, 7.2]], &[0.7], 6, 0.8).unwrap();
    assert_eq!(a, b);
    let one = [42u8, 7];
    let img = ImageView::new(&one, 1, 1, 2).unwrap();
    let out = extract_chips(&img, &[[0.0, 0.0]], &[1.0], 1, 1.0).unwrap();
    assert_eq!((out.data.clone(), out.valid[0]), (vec![42.0, 7.0], true));
    let out = extract_chips(&img, &[[0.0, 0.0]], &[0.0], 2, 1.0).unwrap();
    assert!(out.valid.iter().all(|v| !v));
}

#[test]
fn bad_inputs_are_typed_errors() {
    let data = vec![0u8; 12];
    let img = ImageView::new(&data, 2, 2, 3).unwrap();
    let shape = |e: BevlocError| matches!(e, BevlocError::Shape { ref arg, .. } if arg == "yaws");
    assert!(shape(extract_chips(&img, &[[0.0, 0.0]], &[0.0, 1.0], 4, 1.0).unwrap_err()));
    let value = |e: BevlocError, name: &str| matches!(e, BevlocError::Value { ref arg, .. } if arg == name);
    assert!(value(extract_chips(&img, &[[0.0, 0.0]], &[0.0], 0, 1.0).unwrap_err(), "size"));
    assert!(value(extract_chips(&img, &[[0.0, 0.0]], &[0.0], 4, 0.0).unwrap_err(), "scale"));
    assert!(value(extract_chips(&img, &[[0.0, 0.0]], &[0.0], 4, f64::NAN).unwrap_err(), "scale"));
    let e = extract_chips(&img, &[[0.0, 0.0], [f64::NAN, 1.0]], &[0.0, 0.0], 4, 1.0).unwrap_err();
    assert!(e.to_string().contains("centers: row 1 is not finite"), "{e}");
    assert!(value(extract_chips(&img, &[[0.0, 0.0]], &[f64::INFINITY], 4, 1.0).unwrap_err(), "yaws"));
    assert!(value(extract_chips(&img, &[[0.0, 0.0]], &[0.0], usize::MAX / 2, 1.0).unwrap_err(), "size"));
    assert!(matches!(ImageView::new(&data, 2, 3, 3).unwrap_err(), BevlocError::Shape { .. }));
    assert!(matches!(ImageView::<u8>::new(&[], 0, 3, 3).unwrap_err(), BevlocError::Empty { .. }));
    let empty = extract_chips(&img, &[], &[], 4, 1.0).unwrap();
    assert_eq!((empty.batch, empty.data.len()), (0, 0));
}

#[test]
fn cells_tile_the_crop() {
    let g = cell_grid([100.0, 50.0], 378, 32, 32).unwrap();
    assert_eq!(g.per_axis, 11);
    assert_eq!(g.centers.len(), 121);
    assert_eq!(g.centers[0], [100.0 - 5.0 * 32.0, 50.0 + 5.0 * 32.0]); // a = 0 west, b = 0 south
    assert_eq!(g.centers[1], [100.0 - 5.0 * 32.0, 50.0 + 4.0 * 32.0]); // b grows north
    assert_eq!(g.centers[11], [100.0 - 4.0 * 32.0, 50.0 + 5.0 * 32.0]); // a grows east
    assert_eq!(g.centers[60], [100.0, 50.0]); // the middle cell is centred on the robot
    let g = cell_grid([0.0, 0.0], 64, 32, 16).unwrap();
    assert_eq!(g.per_axis, 3);
    assert_eq!(g.centers[0], [-16.0, 16.0]);
    let g = cell_grid([0.0, 0.0], 64, 32, 64).unwrap();
    assert_eq!((g.per_axis, g.centers[0]), (1, [0.0, 0.0]));
    assert!(cell_grid([0.0, 0.0], 16, 32, 32).unwrap_err().to_string().contains("crop_size"));
    assert!(cell_grid([0.0, 0.0], 64, 32, 0).unwrap_err().to_string().contains("stride"));
    assert!(cell_grid([f64::NAN, 0.0], 64, 32, 32).unwrap_err().to_string().contains("center"));

    let (h, w, c) = (60, 70, 3);
    let data = ramp(h, w, c);
    let img = ImageView::new(&data, h, w, c).unwrap();
    let cells = extract_cells(&img, [35.0, 30.0], 40, 8, 8).unwrap();
    assert_eq!(cells.grid.per_axis, 5);
    let chips = extract_chips(&img, &cells.grid.centers, &vec![0.0; 25], 8, 1.0).unwrap();
    assert_eq!(cells.chips, chips);
    assert!(cells.chips.valid.iter().all(|&v| v));
}

/// Exact bilinear interpolation in f64, the definition the kernels must follow.
fn naive(data: &[f32], h: usize, w: usize, c: usize, u: f64, v: f64, k: usize) -> Option<f64> {
    if !(u >= 0.0 && u <= (w - 1) as f64 && v >= 0.0 && v <= (h - 1) as f64) {
        return None;
    }
    let iu = (u.floor() as usize).min(w.saturating_sub(2));
    let iv = (v.floor() as usize).min(h.saturating_sub(2));
    let (fu, fv) = (u - iu as f64, v - iv as f64);
    let at = |uu: usize, vv: usize| data[(vv.min(h - 1) * w + uu.min(w - 1)) * c + k] as f64;
    let t = at(iu, iv) * (1.0 - fu) + at(iu + 1, iv) * fu;
    let s = at(iu, iv + 1) * (1.0 - fu) + at(iu + 1, iv + 1) * fu;
    Some(t * (1.0 - fv) + s * fv)
}

/// Every path (interior fast paths for 1, 3, 4 channels, edge rows, any other C), for u8 and
/// f32, against the f64 definition — including chips that touch the last row and column.
#[test]
fn all_paths_match_the_definition() {
    let mut seed = 12345u64;
    let mut next = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let (h, w) = (23, 31);
    for c in [1usize, 2, 3, 4, 5] {
        let bytes: Vec<u8> = (0..h * w * c).map(|_| (next() * 256.0) as u8).collect();
        let floats: Vec<f32> = bytes.iter().map(|&b| b as f32 * 0.5 - 20.0).collect();
        let mut centers: Vec<[f64; 2]> = (0..40).map(|_| [next() * 40.0 - 5.0, next() * 30.0 - 4.0]).collect();
        centers.extend([[(w - 1) as f64 - 3.0, (h - 1) as f64 - 3.0], [3.0, 3.0], [15.0, (h - 1) as f64 - 2.5]]);
        let yaws: Vec<f64> = (0..centers.len()).map(|k| if k % 5 == 0 { 0.0 } else { next() * 7.0 - 3.5 }).collect();
        let size = 7;
        let half = size as f64 / 2.0;
        let as_f32: Vec<f32> = bytes.iter().map(|&b| b as f32).collect();
        let out8 = extract_chips(&ImageView::new(&bytes, h, w, c).unwrap(), &centers, &yaws, size, 1.0).unwrap();
        let outf = extract_chips(&ImageView::new(&floats, h, w, c).unwrap(), &centers, &yaws, size, 1.0).unwrap();
        for (b, (center, yaw)) in centers.iter().zip(&yaws).enumerate() {
            let (sin, cos) = yaw.sin_cos();
            for i in 0..size {
                for j in 0..size {
                    let (x, y) = (i as f64 + 0.5 - half, j as f64 + 0.5 - half);
                    let (u, v) = (center[0] + cos * x - sin * y, center[1] - (sin * x + cos * y));
                    let s = (b * size + i) * size + j;
                    for k in 0..c {
                        for (out, data) in [(&out8, &as_f32), (&outf, &floats)] {
                            match naive(data, h, w, c, u, v, k) {
                                Some(want) => {
                                    assert!(out.valid[s], "c{c} b{b} i{i} j{j}: should be valid at ({u}, {v})");
                                    let got = out.data[s * c + k] as f64;
                                    assert!((got - want).abs() < 1e-3, "c{c} b{b} i{i} j{j} k{k}: {got} vs {want}");
                                }
                                None => assert!(!out.valid[s] && out.data[s * c + k] == 0.0),
                            }
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn far_and_huge_chips_are_invalid_and_do_not_disturb_their_neighbours() {
    // The next chip's footprint is prefetched while a chip is sampled: a neighbour far off the
    // map, or one of an enormous scale, must change nothing and overflow nothing.
    let (h, w, c) = (40, 50, 3);
    let data = ramp(h, w, c);
    let img = ImageView::new(&data, h, w, c).unwrap();
    let near = [25.3, 19.7];
    let alone = extract_chips(&img, &[near], &[0.4], 8, 1.0).unwrap();
    for (far, scale) in [([1e15, -1e15], 1.0), ([-3e9, 7e9], 1.0), (near, 1e12)] {
        let out = extract_chips(&img, &[near, far, near], &[0.4, 1.0, 0.4], 8, scale).unwrap();
        let n = 8 * 8;
        if scale == 1.0 {
            assert!(out.valid[n..2 * n].iter().all(|&v| !v) && out.data[n * c..2 * n * c].iter().all(|&x| x == 0.0));
            for b in [0, 2] {
                assert_eq!(&out.data[b * n * c..(b + 1) * n * c], &alone.data[..]);
            }
        } else {
            // every sample of a 1e12-pixel chip lies off the 50 x 40 image
            assert!(out.valid.len() == 3 * n && out.valid.iter().all(|&v| !v));
        }
    }
}
