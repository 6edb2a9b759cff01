//! The Fig. 1 plot renders to PNG and SVG with the bundled font.

use opde_eval::{Policy, PoseDistribution, plot_distribution};
use opde_geom::CandidateGrid;

/// Two bumps: a sharp one at 120° in reflection 0 and a weak broad one at 300° in reflection 1.
fn distribution() -> PoseDistribution {
    let g = CandidateGrid::default();
    let logits: Vec<f32> = (0..720)
        .map(|i| {
            let (r, a) = (i / 360, (i % 360) as f32);
            let d = |c: f32| ((a - c + 540.0) % 360.0) - 180.0;
            if r == 0 {
                -d(120.0).powi(2) / 20.0
            } else {
                -3.0 - d(300.0).powi(2) / 800.0
            }
        })
        .collect();
    PoseDistribution::from_logits(g, &logits).expect("finite")
}

#[test]
fn plot_renders_png_and_svg() {
    let dir = std::env::temp_dir().join(format!("opde-eval-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("writable");
    let d = distribution();
    let outcome = Policy::Pose {
        tau: 0.6,
        window_deg: 15.0,
    }
    .decide(&d)
    .expect("valid");
    let png_path = dir.join("fig1.png");
    plot_distribution(&png_path, &d, &outcome, "pose").expect("draws");
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&png_path).expect("written"),
    ));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("frame");
    assert_eq!((info.width, info.height), (900, 420));
    let px = |c: &[u8]| buf.chunks_exact(3).filter(|p| p == &c).count();
    assert!(px(&[255, 0, 0]) > 100, "the red line is missing");
    assert!(px(&[0, 255, 0]) > 20, "the green dots are missing");
    // Text was drawn: many dark pixels that are not the axes alone.
    assert!(
        buf.chunks_exact(3)
            .filter(|p| p.iter().all(|&v| v < 60))
            .count()
            > 2000
    );

    let svg_path = dir.join("fig1.svg");
    plot_distribution(&svg_path, &d, &outcome, "pose").expect("draws");
    let svg = std::fs::read_to_string(&svg_path).expect("written");
    assert!(
        svg.contains("<svg") && svg.contains("revolution (degrees)") && svg.contains("act"),
        "{}",
        &svg[..200.min(svg.len())]
    );
    assert!(plot_distribution(&dir.join("fig1.jpg"), &d, &outcome, "pose").is_err());
    println!("plot: {}", png_path.display());
}
