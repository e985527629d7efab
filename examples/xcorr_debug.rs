use velmap::smooth::SmoothConfig;
use velmap::spectrum::lines::LineMask;
use velmap::xcorr::{correlation, prepare};
fn main() {
    let a = velmap::cube::read("tests/data/spaxel-38-38.txt".as_ref()).unwrap().spectrum(0);
    let b = velmap::cube::read("tests/data/spaxel-38-26.txt".as_ref()).unwrap().spectrum(0);
    let m = LineMask::new(0.0282, 450.0);
    let pa = prepare(&a, &SmoothConfig::default(), &m).unwrap();
    let pb = prepare(&b, &SmoothConfig::default(), &m).unwrap();
    println!("usable {} {}", pa.n_usable, pb.n_usable);
    for dv in (-800..=800).step_by(100) {
        println!("{dv} {:.5} {:.5}", correlation(&pa, &pb, 4707.1, 6118.6, dv as f64, 50), correlation(&pa, &pb, 6118.6, 7953.3, dv as f64, 50));
    }
}
