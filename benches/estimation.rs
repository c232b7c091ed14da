//! Filter predict+update time at n*m = 120, 400 and 4,000, and detections per second
//! through the measurement step. `cargo bench --bench estimation`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use lcv::estimation::Ekf;
use lcv::formulation::{EstimationSpec, Formulation};
use lcv::perception::{Camera, Coords, Frame, MeasurementSpace, Rejections};
use lcv::plant::{ItemPlant, Plant};

/// A belt of `n` materials and `m` volumes of 0.25 m, a station per material near the end,
/// the camera on the first `lambda` volumes.
fn line(n: usize, m: usize, lambda: usize) -> Formulation {
    let len = m as f64 * 0.25;
    let mut t = format!(
        "name = \"bench\"\n[belt]\nlength_m = {len}\nvolumes = {m}\nstep_s = 1.0\nspeed_min_m_s = 0.1\nspeed_max_m_s = 0.5\naccel_max_m_s2 = 0.02\n[infeed]\ncv = 0.5\n[camera]\nvolumes = {lambda}\n"
    );
    for i in 0..n {
        t += &format!("[[materials]]\nname = \"m{i}\"\nprice = 1.0\ninfeed_per_m = 2.0\n");
        let s = len * (0.5 + 0.4 * i as f64 / n as f64);
        t += &format!("[[stations]]\nmaterial = \"m{i}\"\nstart_m = {s}\nend_m = {}\ncapacity_per_min = 50.0\n", s + 1.0);
    }
    Formulation::from_toml_str(&t, "bench").unwrap()
}

fn filter(c: &mut Criterion) {
    let mut g = c.benchmark_group("ekf_predict_update");
    // (n, m, lambda): 3 x 40 (paper-3mat), 4 x 100, 4 x 1000 with a camera of 20 volumes (5 m)
    // and of 200 (a fifth of the belt).
    for (n, m, lambda) in [(3usize, 40usize, 8usize), (4, 100, 20), (4, 1000, 20), (4, 1000, 200)] {
        let f = line(n, m, lambda);
        let model = f.model();
        let spec = EstimationSpec::default();
        let x0 = vec![0.5; n * m];
        let mut ekf = Ekf::new(&model, &spec, &x0, 0.1, lambda);
        let phi = vec![0.5; n];
        let var = vec![0.05; n];
        let z = vec![0.4; n * lambda];
        let r = model.r_from_speed(0.3);
        g.bench_with_input(BenchmarkId::from_parameter(format!("nm{}_lambda{}", n * m, lambda)), &(), |b, _| {
            b.iter(|| {
                ekf.predict(r, &phi, &var);
                ekf.update(0, lambda, &z)
            })
        });
    }
    g.finish();
    // The two halves at n*m = 4,000 (lambda = 20), to see where the time goes.
    let (n, m, lambda) = (4usize, 1000usize, 20usize);
    let f = line(n, m, lambda);
    let model = f.model();
    let mut ekf = Ekf::new(&model, &EstimationSpec::default(), &vec![0.5; n * m], 0.1, lambda);
    let (phi, var, z) = (vec![0.5; n], vec![0.05; n], vec![0.4; n * lambda]);
    let r = model.r_from_speed(0.3);
    let mut g = c.benchmark_group("ekf_halves_nm4000_lambda20");
    g.bench_function("predict", |b| b.iter(|| ekf.predict(r, &phi, &var)));
    g.bench_function("update", |b| b.iter(|| ekf.update(0, lambda, &z)));
    g.finish();
}

fn measurement(c: &mut Criterion) {
    let f = Formulation::load("paper-3mat").unwrap();
    let mut plant = ItemPlant::new(&f, 1);
    let mut cam = Camera::new(&f, 1);
    let infeed = f.infeed_series(400, 1).unwrap();
    let r = f.model().r_from_speed(0.3);
    let mut frames = Vec::new();
    for k in 0..400 {
        plant.step(r, infeed.at(k));
        let mut fr = Frame::default();
        cam.frame(&plant, k as u64, k as f64, Coords::Pixel, &mut fr);
        frames.push(fr);
    }
    let dets: usize = frames.iter().map(|f| f.detections.len()).sum();
    let space = MeasurementSpace::from_formulation(&f);
    let mut z = vec![0.0; space.len()];
    let mut g = c.benchmark_group("measurement");
    g.throughput(Throughput::Elements(dets as u64));
    g.bench_function(format!("pixel_frames_{dets}_detections"), |b| {
        b.iter(|| {
            let mut rej = Rejections::default();
            for fr in &frames {
                z.iter_mut().for_each(|v| *v = 0.0);
                space.accumulate(fr, &mut z, &mut rej);
            }
            rej.accepted
        })
    });
    g.finish();
}

criterion_group!(benches, filter, measurement);
criterion_main!(benches);
