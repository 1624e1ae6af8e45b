//! Times DIS on two PNG frames, for comparison with OpenCV on the same frames
//! (`tools/compare_opencv.py` does this through the CLI). Usage:
//! `RAYON_NUM_THREADS=1 dis_timing <frame0.png> <frame1.png> [repeats] [key=value ...]`;
//! prints the median and minimum milliseconds of `repeats` calls after two warm-up calls, and a
//! checksum of the flow's bits.

use std::path::Path;
use std::time::Instant;

use harness::flow::registry::build_dense;
use harness::params::parse_key_values;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        return Err("usage: dis_timing <frame0.png> <frame1.png> [repeats] [key=value ...]".into());
    }
    let a = datasets::png_io::read_gray(Path::new(&args[0]))?;
    let b = datasets::png_io::read_gray(Path::new(&args[1]))?;
    let repeats: usize = args.get(2).map_or(Ok(30), |s| s.parse())?;
    let params = parse_key_values(args.get(3..).unwrap_or(&[]))?;
    let method = build_dense("dis", &params)?;
    let flow = method.compute(&a, &b)?;
    method.compute(&a, &b)?;
    // FNV-1a over the flow's bits, to check that an optimisation keeps the output identical.
    let (u, v) = (flow.u(), flow.v());
    let checksum = u.iter().chain(v).fold(0xcbf2_9ce4_8422_2325u64, |h, x| {
        (h ^ u64::from(x.to_bits())).wrapping_mul(0x0100_0000_01b3)
    });
    let mut ms: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let t = Instant::now();
            let flow = method.compute(&a, &b);
            let e = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(flow).map(|_| e)
        })
        .collect::<Result<_, _>>()?;
    ms.sort_by(f64::total_cmp);
    println!(
        "{}x{} {:?}: median {:.2} ms, min {:.2} ms over {}, flow checksum {checksum:016x}",
        a.width(),
        a.height(),
        method.params().get("preset"),
        ms[ms.len() / 2],
        ms[0],
        ms.len()
    );
    Ok(())
}
