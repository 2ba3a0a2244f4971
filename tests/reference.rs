//! Against Mitsuba 3: the glTF Cornell box rendered here and by `tools/reference` (the tracer's
//! own material and light model in Mitsuba, 65 536 samples per pixel; see that folder's README)
//! must agree within what both images' noise allows, and the error must fall as 1/spp.
//! Also the headless CLI (`examples/render.rs`): it renders, and rejects bad input.

use crate::common::GPU;
use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy_path_tracer::offline::{
    RenderedImage, gltf_camera, headless_app, luminance, read_accumulation, run_until_samples,
    spawn_gltf,
};
use bevy_path_tracer::output::read_exr;
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scene_file::CameraSource;
use std::path::{Path, PathBuf};
use std::process::Command;

const CORNELL: &str = "../shared/scenes/cornell-box-gltf/CornellBox.glb";
const FIXTURES: &str = "tests/fixtures/reference";

/// The reference image, and each pixel's luminance variance of the mean. The variance file
/// holds per-channel variances; luminance mixes correlated channels, so its variance is bounded
/// by assuming perfect correlation: Var(Σ wᵢ Xᵢ) ≤ (Σ wᵢ σᵢ)².
pub(crate) fn reference(name: &str) -> (UVec2, Vec<f32>, Vec<f32>) {
    let (size, mean) = read_exr(&Path::new(FIXTURES).join(format!("{name}.exr"))).unwrap();
    let (var_size, var) = read_exr(&Path::new(FIXTURES).join(format!("{name}_var.exr"))).unwrap();
    assert_eq!(size, var_size);
    let w = Vec3::new(0.2126, 0.7152, 0.0722);
    let variance = var
        .iter()
        .map(|v| w.dot(v.max(Vec3::ZERO).map(f32::sqrt)).powi(2))
        .collect();
    (size, mean.iter().map(|c| luminance(*c)).collect(), variance)
}

/// A headless app showing `file` from the view `tools/reference` uses (the file's first camera
/// or the fallback), at `size`, depth `max_bounces`, black background, no ambient light.
fn gltf_app(file: &str, size: UVec2, max_bounces: u32) -> (App, Entity) {
    gltf_app_lit(file, size, max_bounces, Color::BLACK)
}

/// [`gltf_app`] with `background` as the radiance of escaping rays.
fn gltf_app_lit(file: &str, size: UVec2, max_bounces: u32, background: Color) -> (App, Entity) {
    let mut app = headless_app();
    app.insert_resource(GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    })
    .insert_resource(ClearColor(background));
    let root = spawn_gltf(&mut app, Path::new(file)).unwrap();
    let tracer = PathTracer {
        max_bounces,
        max_samples: 0,
        ..default()
    };
    let (camera, _, source) = gltf_camera(&mut app, root, None, size, tracer).unwrap();
    if file.ends_with("CornellBox.glb") {
        assert_eq!(source, CameraSource::Fallback);
    }
    (app, camera)
}

/// relMSE of the luminance, mean((I − R)² / (R² + 0.01)), and the value and standard deviation
/// that unbiased images with these per-pixel variances predict: E[(I − R)²] = Var I + Var R,
/// and with Gaussian errors each term has variance 2 E².
pub(crate) fn rel_mse(
    image: &RenderedImage,
    reference: &[f32],
    reference_var: &[f32],
) -> (f64, f64, f64) {
    rel_mse_over(
        image,
        reference,
        reference_var,
        &vec![true; reference.len()],
    )
}

/// [`rel_mse`] over the pixels where `keep` holds.
fn rel_mse_over(
    image: &RenderedImage,
    reference: &[f32],
    reference_var: &[f32],
    keep: &[bool],
) -> (f64, f64, f64) {
    let n = keep.iter().filter(|&&k| k).count() as f64;
    let (mut measured, mut predicted, mut spread) = (0.0, 0.0, 0.0);
    for (p, &r) in reference.iter().enumerate() {
        if !keep[p] {
            continue;
        }
        let i = luminance(image.radiance[p]) as f64;
        let denominator = (r as f64).powi(2) + 0.01;
        let var_i = image.luminance_variance(p) as f64 / image.samples as f64;
        let e = (var_i + reference_var[p] as f64) / denominator;
        measured += (i - r as f64).powi(2) / denominator;
        predicted += e;
        spread += 2.0 * e * e;
    }
    (measured / n, predicted / n, spread.sqrt() / n)
}

#[test]
fn cornell_box_agrees_with_mitsuba_and_converges_as_one_over_spp() {
    if !Path::new(CORNELL).exists() {
        panic!("{CORNELL} is missing: the shared scenes must sit beside the checkout");
    }
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (size, reference, reference_var) = reference("cornell_box_64");
    let (mut app, camera) = gltf_app(CORNELL, size, 8);
    // Roulette from bounce 3, not the default 5: paths that live longer reach the ceiling beside
    // the light more often, and its d⁻⁴ light-sampling weight (below) then reaches every pixel
    // through indirect light, so at 16 spp four runs have not yet seen the tail and the fitted
    // slope flattens (−0.78 in one run). The estimator is the same; the default setting is held
    // against Mitsuba in tests/export.rs.
    app.world_mut()
        .get_mut::<PathTracer>(camera)
        .unwrap()
        .russian_roulette_depth = 3;
    // This box's light hangs 0.89 mm below the ceiling and lights it from behind: on the
    // ceiling around the light, light sampling's geometry term grows as d⁻⁴, so a few very
    // bright samples dominate those pixels' error for many samples (they are unbiased; the
    // full-image bound below includes them). The slope is fitted to the mean over independent
    // renders of the relMSE below the ceiling: the rows under the light's image plus a margin
    // of a quarter of the image.
    const RUNS: u32 = 4;
    let light_rows = (0..size.y)
        .filter(|&y| (0..size.x).any(|x| reference[(y * size.x + x) as usize] > 10.0))
        .max()
        .expect("the reference shows the light");
    let first_row = light_rows + size.y / 4;
    let keep: Vec<bool> = (0..reference.len())
        .map(|p| p as u32 / size.x >= first_row)
        .collect();
    let checkpoints = [16, 32, 64, 128, 256];
    let mut curve = vec![(0.0, 0.0, 0.0, 0.0); checkpoints.len()];
    let mut image = None;
    for seed in 0..RUNS {
        {
            let mut tracer = app.world_mut().get_mut::<PathTracer>(camera).unwrap();
            tracer.seed = seed;
            tracer.reset = true;
        }
        app.update();
        for (i, &spp) in checkpoints.iter().enumerate() {
            run_until_samples(&mut app, camera, spp).unwrap();
            let img = read_accumulation(&mut app, camera).unwrap();
            assert_eq!(img.size, size);
            let (measured, predicted, spread) = rel_mse(&img, &reference, &reference_var);
            let away = rel_mse_over(&img, &reference, &reference_var, &keep).0;
            let n = RUNS as f64;
            curve[i].0 += img.samples as f64 / n;
            curve[i].3 += away / n;
            curve[i].1 += measured / n;
            curve[i].2 += predicted / n;
            if seed == 0 && i == checkpoints.len() - 1 {
                image = Some((img, measured, predicted, spread));
            }
        }
    }
    let (image, measured, predicted, spread) = image.unwrap();
    // The bound the noise predicts: the expected relMSE plus four of its standard deviations.
    let bound = predicted + 4.0 * spread;
    assert!(
        measured <= bound,
        "relMSE {measured:.3e} at {} spp exceeds the {bound:.3e} that the images' variances \
         allow (expected {predicted:.3e}); curve {curve:?}",
        image.samples
    );
    // Bias would hide in the relMSE at this noise level; the mean over the image is 64² times
    // more precise.
    let (ours, theirs, sigma) = means(&image, &reference, &reference_var);
    assert!(
        (ours - theirs).abs() <= 4.0 * sigma,
        "mean luminance {ours:.5} against Mitsuba's {theirs:.5} (σ {sigma:.2e})"
    );
    // Unbiased and converging: relMSE ∝ spp⁻¹ (least-squares slope in log–log). `curve` holds
    // (spp, relMSE, its prediction, relMSE away from the light), each a mean over the runs.
    let points: Vec<(f64, f64)> = curve.iter().map(|c| (c.0.ln(), c.3.ln())).collect();
    let mx = points.iter().map(|p| p.0).sum::<f64>() / points.len() as f64;
    let my = points.iter().map(|p| p.1).sum::<f64>() / points.len() as f64;
    let slope = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
        / points.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    eprintln!("relMSE slope {slope:.3}; curve {curve:?}");
    assert!(
        (-1.15..=-0.85).contains(&slope),
        "log–log slope {slope:.3} of relMSE against spp; curve {curve:?}"
    );
}

/// The image's mean luminance, the reference's, and the standard deviation of their
/// difference that the per-pixel variances predict.
pub(crate) fn means(
    image: &RenderedImage,
    reference: &[f32],
    reference_var: &[f32],
) -> (f64, f64, f64) {
    let n = reference.len() as f64;
    let ours = image
        .radiance
        .iter()
        .map(|c| luminance(*c) as f64)
        .sum::<f64>()
        / n;
    let theirs = reference.iter().map(|&r| r as f64).sum::<f64>() / n;
    let sigma = (0..reference.len())
        .map(|p| {
            image.luminance_variance(p) as f64 / image.samples as f64 + reference_var[p] as f64
        })
        .sum::<f64>()
        .sqrt()
        / n;
    (ours, theirs, sigma)
}

/// Renders `samples` spp and holds the image to `fixture`: relMSE within the prediction of both
/// images' variances plus 4σ, and the mean luminance within 4σ.
/// Returns the relMSE bound.
fn assert_agrees_with_reference(app: &mut App, camera: Entity, samples: u32, fixture: &str) -> f64 {
    let (_, reference, reference_var) = reference(fixture);
    run_until_samples(app, camera, samples).unwrap();
    let image = read_accumulation(app, camera).unwrap();
    let (measured, predicted, spread) = rel_mse(&image, &reference, &reference_var);
    let bound = predicted + 4.0 * spread;
    eprintln!("{fixture}: relMSE {measured:.3e}, expected {predicted:.3e}, bound {bound:.3e}");
    assert!(
        measured <= bound,
        "{fixture}: relMSE {measured:.3e} exceeds the {bound:.3e} that the images' variances \
         allow (expected {predicted:.3e})"
    );
    let (ours, theirs, sigma) = means(&image, &reference, &reference_var);
    assert!(
        (ours - theirs).abs() <= 4.0 * sigma,
        "{fixture}: mean luminance {ours:.5} against Mitsuba's {theirs:.5} (σ {sigma:.2e})"
    );
    bound
}

/// An equirectangular environment alone lights a diffuse floor and a rough metal quad
/// (`env_probe.gltf`, `tools/reference/make_env_probe.py`): the sky seen directly, its
/// reflection, the sun's shadow and the floor it lights agree with Mitsuba's render of the same
/// file and HDR. The beach's sun is a thousand times brighter than the texels around it, so a
/// light sample weighed by a neighbour's density shows here as a floor twice too bright in
/// places.
#[test]
fn environment_lighting_agrees_with_mitsuba() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = reference("env_probe_64").0;
    let (mut app, camera) = gltf_app(&format!("{FIXTURES}/env_probe.gltf"), size, 8);
    let image = app
        .world_mut()
        .resource_mut::<Assets<Image>>()
        .add(crate::common::beach_hdr());
    app.world_mut()
        .entity_mut(camera)
        .insert(PathTracedEnvironment { image, ..default() });
    assert_agrees_with_reference(&mut app, camera, 512, "env_probe_64");
}

/// A directional light with a sun disc 0.15 rad across lights the same floor and quad
/// (`sun_probe.gltf`, `make_env_probe.py --sun`): the disc comes in through the light's glTF
/// extras, and the soft shadow's penumbra and the quad's glossy reflection of the disc agree with
/// Mitsuba's render of the file.
#[test]
fn sun_disc_agrees_with_mitsuba() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = reference("sun_probe_64").0;
    let (mut app, camera) = gltf_app(&format!("{FIXTURES}/sun_probe.gltf"), size, 8);
    let mut discs = app.world_mut().query::<&SunDisc>();
    let discs: Vec<f32> = discs
        .iter(app.world())
        .map(|d| d.angular_diameter)
        .collect();
    assert_eq!(discs, [0.15], "the sun disc from the light's extras");
    assert_agrees_with_reference(&mut app, camera, 256, "sun_probe_64");
}

/// The two helmets of `../shared/scenes`, lit by a white background (the files have no lights),
/// against their Mitsuba references: base colour, metallic-roughness, emissive and normal maps,
/// with the tracer's tangent frames rebuilt in `tools/reference`. Each image without its normal
/// maps must fall outside the bound, which shows the test sees them.
///
/// Both renderers use the same tangents, so each bound is the one the noise predicts. The
/// FlightHelmet carries glTF tangents. The DamagedHelmet has none: Bevy generates MikkTSpace
/// tangents on loading, so its reference is rendered from the file as `examples/export.rs
/// --gltf` writes it back out, tangents included (the reference tool's own per-vertex average
/// of UV derivatives had put that image at 4.9e-4 against the 3.7e-4 its noise predicts).
#[test]
fn helmets_agree_with_mitsuba_normal_maps_included() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    for (file, fixture) in [
        (
            "../shared/scenes/flight-helmet/FlightHelmet.gltf",
            "flight_helmet_64",
        ),
        (
            "../shared/scenes/damaged-helmet/DamagedHelmet.glb",
            "damaged_helmet_64",
        ),
    ] {
        let (size, reference, reference_var) = reference(fixture);
        let (mut app, camera) = gltf_app_lit(file, size, 8, Color::WHITE);
        let bound = assert_agrees_with_reference(&mut app, camera, 256, fixture);
        let mapped = edit_materials(&mut app, |m| m.normal_map_texture.take().is_some());
        assert!(mapped > 0, "{fixture} has no normal maps");
        let flat = render_again(&mut app, camera, 256);
        let (measured_flat, _, _) = rel_mse(&flat, &reference, &reference_var);
        eprintln!("{fixture} without normal maps: relMSE {measured_flat:.3e}");
        assert!(
            measured_flat > bound,
            "{fixture} without its normal maps: relMSE {measured_flat:.3e}, within the bound \
             {bound:.3e}, so the test cannot see them"
        );
    }
}

#[test]
fn one_triangle_lands_on_the_same_pixels_as_in_mitsuba() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (size, reference, reference_var) = reference("one_triangle_64");
    let file = format!("{FIXTURES}/one_triangle.gltf");
    let (mut app, camera) = gltf_app(&file, size, 0);
    run_until_samples(&mut app, camera, 256).unwrap();
    let image = read_accumulation(&mut app, camera).unwrap();
    // Covered pixels (any sample on the triangle) must match exactly in extent.
    let covered = |v: f32| v > 0.0;
    for (p, &theirs) in reference.iter().enumerate() {
        let (x, y) = (p as u32 % size.x, p as u32 / size.x);
        let ours = luminance(image.radiance[p]);
        assert_eq!(
            covered(ours),
            covered(theirs),
            "pixel ({x}, {y}): ours {ours}, Mitsuba {theirs}"
        );
    }
    let (measured, predicted, spread) = rel_mse(&image, &reference, &reference_var);
    assert!(
        measured <= predicted + 4.0 * spread,
        "relMSE {measured:.3e}, expected {predicted:.3e} ± {spread:.1e}"
    );
}

/// The `render` example, built by `cargo test` beside this binary.
/// The glass demo scene as `examples/export.rs --scene glass` writes it (clear, frosted, thin and
/// coloured glass, water and a high-IOR ball over a checkered floor) against Mitsuba's render of
/// the file: transmission, IOR, rough refraction, total internal reflection, thin walls and
/// Beer–Lambert absorption through `KHR_materials_transmission`, `_ior` and `_volume`. Both
/// renderers light it by a white sky alone, without the file's sun (`--no-punctual-lights`):
/// the sun's 0.5° disc seen through glass and in its caustics is found by so few paths that the
/// mean of 256 samples falls short of it by many of its own standard errors, in both renderers
/// alike. With its glass made opaque the image must fall outside the bound, which shows the test
/// sees the transmission.
#[test]
fn glass_agrees_with_mitsuba() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let fixture = format!("{FIXTURES}/glass.glb");
    // The committed file (what Mitsuba rendered) is the exporter's output for the scene.
    let exported = std::env::temp_dir().join(format!("bpt_glass_{}.glb", std::process::id()));
    let out = Command::new(example_binary("export"))
        .args(["--scene", "glass", "--size", "64x64", "--out"])
        .arg(&exported)
        .env("XDG_RUNTIME_DIR", "/tmp")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "export failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        std::fs::read(&exported).unwrap() == std::fs::read(&fixture).unwrap(),
        "{fixture} is stale: regenerate it with `cargo run --release --example export -- --scene glass --size 64x64 --out {fixture}` and its reference (tools/reference/README.md)"
    );
    std::fs::remove_file(&exported).ok();

    let (size, reference, reference_var) = reference("glass_64");
    let (mut app, camera) = gltf_app_lit(&fixture, size, 8, Color::WHITE);
    let mut suns = app
        .world_mut()
        .query_filtered::<Entity, With<DirectionalLight>>();
    let suns: Vec<Entity> = suns.iter(app.world()).collect();
    assert_eq!(suns.len(), 1, "the glass scene's sun");
    for sun in suns {
        app.world_mut().despawn(sun);
    }
    let bound = assert_agrees_with_reference(&mut app, camera, 256, "glass_64");
    let glass = edit_materials(&mut app, |m| {
        let transmissive = m.specular_transmission > 0.0;
        m.specular_transmission = 0.0;
        transmissive
    });
    assert!(glass >= 2, "{glass} transmissive materials in {fixture}");
    let opaque = render_again(&mut app, camera, 256);
    let (measured, _, _) = rel_mse(&opaque, &reference, &reference_var);
    eprintln!("glass_64 with opaque glass: relMSE {measured:.3e}");
    assert!(
        measured > bound,
        "glass_64 with its glass made opaque: relMSE {measured:.3e}, within the bound {bound:.3e}, \
         so the test cannot see the transmission"
    );
}

/// Applies `edit` to every material and returns how many it changed (`edit` says).
fn edit_materials(app: &mut App, mut edit: impl FnMut(&mut StandardMaterial) -> bool) -> u32 {
    let ids: Vec<_> = app
        .world()
        .resource::<Assets<StandardMaterial>>()
        .ids()
        .collect();
    let mut materials = app.world_mut().resource_mut::<Assets<StandardMaterial>>();
    ids.into_iter()
        .map(|id| u32::from(edit(&mut materials.get_mut(id).unwrap())))
        .sum()
}

/// Restarts `camera`'s accumulation and renders `samples` samples again.
fn render_again(app: &mut App, camera: Entity, samples: u32) -> RenderedImage {
    app.world_mut().get_mut::<PathTracer>(camera).unwrap().reset = true;
    app.update();
    run_until_samples(app, camera, samples).unwrap();
    read_accumulation(app, camera).unwrap()
}

/// An example binary that `cargo test` built beside the test binary.
fn example_binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let path = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("examples")
        .join(name);
    assert!(
        path.exists(),
        "{} is missing (cargo test builds it)",
        path.display()
    );
    path
}

fn render_cli() -> PathBuf {
    example_binary("render")
}

/// The convergence benchmark on a fixture: a row per spp level, each with a GPU time (every frame
/// of each level timed) within the level's wall time; and a run required on another adapter
/// fails before it measures anything.
#[test]
fn convergence_times_every_level_and_refuses_another_adapter() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let cli = example_binary("convergence");
    let dir = std::env::temp_dir().join(format!(
        "bevy_path_tracer_convergence_{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let fixture = format!("{FIXTURES}/sun_probe_64.exr");
    let run = |extra: &[&str]| {
        Command::new(&cli)
            .args(["--fixture", &fixture, "--max-spp", "8", "--independent"])
            .arg("--out-dir")
            .arg(&dir)
            .args(extra)
            .env("XDG_RUNTIME_DIR", "/tmp")
            .output()
            .unwrap()
    };
    let csv_path = dir.join("convergence_sun_probe_64.csv");
    let refused = run(&["--require-adapter", "no such adapter"]);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("not one named like \"no such adapter\""),
        "{stderr}"
    );
    assert!(!csv_path.exists(), "measured on the wrong adapter");

    let out = run(&[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("renderer,scene,adapter,spp,seconds,gpu_seconds,relmse,flip,rays")
    );
    let mut levels = Vec::new();
    for line in lines {
        // The adapter's name may hold commas (it is quoted); the fields after it do not.
        let f: Vec<&str> = line.rsplitn(7, ',').collect();
        let [rays, _flip, relmse, gpu, seconds, spp, _] = f[..] else {
            panic!("{line}");
        };
        let (seconds, gpu): (f64, f64) = (seconds.parse().unwrap(), gpu.parse().unwrap());
        assert!(
            gpu > 0.0 && gpu <= seconds,
            "{line}: GPU time beyond the wall time"
        );
        assert!(relmse.parse::<f64>().unwrap().is_finite(), "{line}");
        assert!(rays.parse::<u64>().unwrap() > 0, "{line}");
        levels.push(spp.parse::<u32>().unwrap());
    }
    assert_eq!(levels, [1, 2, 4, 8]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_renders_exr_and_png_and_rejects_bad_input() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let cli = render_cli();
    let dir = std::env::temp_dir().join(format!("bevy_path_tracer_cli_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (exr, png, stats) = (dir.join("t.exr"), dir.join("t.png"), dir.join("t.json"));
    let triangle = format!("{FIXTURES}/one_triangle.gltf");
    let run = |args: &[&std::ffi::OsStr]| {
        Command::new(&cli)
            .args(args)
            .env("XDG_RUNTIME_DIR", "/tmp")
            .output()
            .unwrap()
    };
    // The triangle at 40×30, 4 spp, emission only, with `extra` options.
    let render_triangle = |extra: &[&std::ffi::OsStr]| {
        let base = [
            triangle.as_str(),
            "--spp",
            "4",
            "--size",
            "40x30",
            "--max-bounces",
            "0",
        ];
        let args: Vec<&std::ffi::OsStr> = base
            .iter()
            .map(std::ffi::OsStr::new)
            .chain(extra.iter().copied())
            .collect();
        run(&args)
    };
    let out = render_triangle(&[
        "--out".as_ref(),
        exr.as_os_str(),
        "--out".as_ref(),
        png.as_os_str(),
        "--stats".as_ref(),
        stats.as_os_str(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "render failed: {stderr}");
    let (size, pixels) = read_exr(&exr).unwrap();
    assert_eq!(size, UVec2::new(40, 30));
    // The triangle emits (2, 1, 0.5): covered pixels are that times their coverage.
    let brightest = pixels.iter().map(|c| c.x).fold(0.0, f32::max);
    assert!((brightest - 2.0).abs() < 1e-4, "brightest red {brightest}");
    assert!(
        pixels
            .iter()
            .all(|c| (c.y - c.x * 0.5).abs() < 1e-5 && c.is_finite())
    );
    let png = image::open(&png).unwrap();
    assert_eq!((png.width(), png.height()), (40, 30));
    let json = std::fs::read_to_string(&stats).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&json).unwrap_or_else(|e| panic!("{e}: {json}"));
    assert_eq!(v["samples"], 4, "{json}");
    assert_eq!(v["rays"], 4800, "{json}");
    assert!(
        v["adapter"].as_str().is_some_and(|a| !a.is_empty()),
        "{json}"
    );
    assert!(
        v["wall_seconds"].as_f64().is_some_and(|s| s > 0.0),
        "{json}"
    );
    // Every adapter the tests run on has timestamps inside passes, lavapipe too, whose figure is
    // the time its threads ran the trace work: within the trace's own wall time.
    let trace = v["trace_seconds"].as_f64().unwrap_or(0.0);
    assert!(
        v["gpu_seconds"]
            .as_f64()
            .is_some_and(|s| s > 0.0 && s <= trace),
        "{json}"
    );

    // Another seed, another random sequence: the jittered coverage of the edge pixels changes.
    let reseeded = dir.join("seed.exr");
    let out = render_triangle(&[
        "--seed".as_ref(),
        "9".as_ref(),
        "--out".as_ref(),
        reseeded.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "render --seed failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (_, other) = read_exr(&reseeded).unwrap();
    assert_ne!(pixels, other, "--seed 9 rendered the same samples");

    // Rays that miss the triangle see the background radiance, or the environment map.
    let lit = dir.join("background.exr");
    let out = render_triangle(&[
        "--background".as_ref(),
        "0.5,0.25,0.125".as_ref(),
        "--out".as_ref(),
        lit.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "render --background failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (_, background) = read_exr(&lit).unwrap();
    assert_eq!(background[0], Vec3::new(0.5, 0.25, 0.125), "a missed pixel");
    let sky = format!(
        "{}/../shared/scenes/envmaps/spiaggia_di_mondello_1k.hdr",
        env!("CARGO_MANIFEST_DIR")
    );
    if Path::new(&sky).exists() {
        let out = render_triangle(&[
            "--env".as_ref(),
            sky.as_ref(),
            "--out".as_ref(),
            lit.as_os_str(),
        ]);
        assert!(
            out.status.success(),
            "render --env failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let (_, env) = read_exr(&lit).unwrap();
        let missed: Vec<Vec3> = env
            .iter()
            .zip(&pixels)
            .filter(|(_, p)| **p == Vec3::ZERO)
            .map(|(e, _)| *e)
            .collect();
        assert!(missed.len() > 100, "{} missed pixels", missed.len());
        assert!(
            missed
                .iter()
                .all(|c| c.is_finite() && c.min_element() > 0.0),
            "the sky is not seen"
        );
        assert!(missed.iter().any(|c| *c != missed[0]), "a uniform sky");
    }

    let corrupt = dir.join("corrupt.glb");
    std::fs::write(&corrupt, b"glTF\x02\x00\x00\x00 not really").unwrap();
    let corrupt = corrupt.to_string_lossy().into_owned();
    let exr = exr.to_string_lossy().into_owned();
    for (args, says) in [
        (vec!["/nowhere/scene.glb", "--out", &exr], "no such file"),
        (vec![corrupt.as_str(), "--out", &exr], "corrupt.glb"),
        (
            vec![triangle.as_str(), "--size", "0x64", "--out", &exr],
            "at least 1",
        ),
        (
            vec![triangle.as_str(), "--size", "64", "--out", &exr],
            "not WxH",
        ),
        (
            vec![triangle.as_str(), "--frobnicate", "--out", &exr],
            "unknown option --frobnicate",
        ),
        (
            vec![triangle.as_str(), "--spp", "many", "--out", &exr],
            "--spp",
        ),
        (
            vec![triangle.as_str(), "--seed", "-1", "--out", &exr],
            "--seed",
        ),
        (
            vec![triangle.as_str(), "--camera", "3", "--out", &exr],
            "camera 3",
        ),
        (
            vec![triangle.as_str(), "--out", "image.jpg"],
            ".exr or .png",
        ),
        (vec![triangle.as_str()], "nothing to write"),
        (
            vec![triangle.as_str(), "--background", "1,2", "--out", &exr],
            "is not r,g,b",
        ),
        (
            vec![
                triangle.as_str(),
                "--env",
                "/nowhere/sky.hdr",
                "--out",
                &exr,
            ],
            "no such file",
        ),
    ] {
        let os_args: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
        let out = run(&os_args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(
            out.status.code().is_some(),
            "{args:?} died from a signal: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
        assert!(
            stderr.contains(says),
            "{args:?}: expected {says:?} in {stderr}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn images_do_not_depend_on_the_scene_scale() {
    // The glTF Cornell box is in millimetres; the same box scaled to metres must render the
    // same image (ray-origin offsets once made a floor at y = 0 shadow itself at ±500).
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(16, 16);
    let mut means = Vec::new();
    for scale in [1.0f32, 0.001] {
        let (mut app, camera) = gltf_app(CORNELL, size, 2);
        let mut roots = app
            .world_mut()
            .query_filtered::<Entity, With<bevy::world_serialization::WorldAssetRoot>>();
        let root = roots.single(app.world()).unwrap();
        app.world_mut()
            .entity_mut(root)
            .insert(Transform::from_scale(Vec3::splat(scale)));
        let mut transform = *app.world().get::<Transform>(camera).unwrap();
        transform.translation *= scale;
        app.world_mut().entity_mut(camera).insert(transform);
        if let Some(Projection::Perspective(p)) =
            app.world_mut().get_mut::<Projection>(camera).as_deref_mut()
        {
            p.near *= scale;
        }
        let image = bevy_path_tracer::offline::render(&mut app, camera, 64).unwrap();
        means.push(image.mean_luminance());
    }
    let ((a, sa), (b, sb)) = (means[0], means[1]);
    assert!(
        (a - b).abs() <= 4.0 * (sa * sa + sb * sb).sqrt(),
        "millimetres {a} ± {sa}, metres {b} ± {sb}"
    );
}
