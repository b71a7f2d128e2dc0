//! Timing of `extract_chips` without Python: `cargo run --release --example chipbench [H] [B] [S]`.
use _core::tiling::{extract_chips, ImageView};

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("integer argument")).collect();
    let (h, n, s) = (*args.first().unwrap_or(&4096), *args.get(1).unwrap_or(&256), *args.get(2).unwrap_or(&64));
    let (w, c) = (h, 3usize);
    let data: Vec<u8> = (0..h * w * c).map(|k| (k % 251) as u8).collect();
    let img = ImageView::new(&data, h, w, c).unwrap();
    let centers: Vec<[f64; 2]> = (0..n).map(|k| [s as f64 + ((13.7 * k as f64) % (h - 2 * s) as f64), s as f64 + ((11.3 * k as f64) % (h - 2 * s) as f64)]).collect();
    let yaws: Vec<f64> = (0..n).map(|k| k as f64 * 0.1).collect();
    for _ in 0..3 {
        let t = std::time::Instant::now();
        let out = extract_chips(&img, &centers, &yaws, s, 1.0).unwrap();
        let dt = t.elapsed().as_secs_f64();
        println!("{:.2} ms {:.1} ns/sample (check {})", dt * 1e3, dt / (n * s * s) as f64 * 1e9, out.data[out.data.len() / 2]);
    }
}
