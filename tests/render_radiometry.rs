//! Closed-form radiometry on analytic scenes: what the VIS renderer must get exactly right
//! before any sensor or model detail matters.

use nalgebra::Vector3;
use vistir::camera::Intrinsics;
use vistir::render::mesh::{
    EmissionTexture, Material, Mesh, Part, TargetModel, ThermalOptics, VisOptics,
};
use vistir::render::trace::{Sampling, Scene, View};
use vistir::render::vis::{VisLight, render_vis};

const S: f64 = 1361.0;
const RHO: f64 = 0.6;

fn lambert(rho: f64) -> Material {
    Material {
        name: "lambert".into(),
        vis: VisOptics {
            diffuse: rho,
            specular: 0.0,
            roughness: 0.5,
        },
        thermal: ThermalOptics {
            absorptivity: 1.0 - rho,
            emissivity: 0.8,
        },
    }
}

fn model(mesh: Mesh) -> TargetModel {
    TargetModel {
        name: "analytic".into(),
        mesh,
        materials: vec![lambert(RHO)],
        parts: vec![Part {
            name: "body".into(),
            heat_capacity_j_per_k: 1.0,
            internal_power_w: 0.0,
        }],
        links: vec![],
        emission_texture: EmissionTexture {
            amplitude_k: 0.0,
            scale_m: 1.0,
        },
    }
}

fn cuboid(mesh: &mut Mesh, lo: [f64; 3], hi: [f64; 3]) {
    mesh.push_box(Vector3::from(lo), Vector3::from(hi), 0, 0);
}

/// A unit-radius icosphere with `levels` subdivisions, outward wound.
fn icosphere(levels: usize) -> Mesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut pts: Vec<Vector3<f64>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vector3::new(p[0], p[1], p[2]).normalize())
    .collect();
    let mut faces: Vec<[usize; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid = std::collections::HashMap::new();
        let mut midpoint = |a: usize, b: usize, pts: &mut Vec<Vector3<f64>>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                pts.push(((pts[a] + pts[b]) / 2.0).normalize());
                pts.len() - 1
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for [a, b, c] in faces {
            let (ab, bc, ca) = (
                midpoint(a, b, &mut pts),
                midpoint(b, c, &mut pts),
                midpoint(c, a, &mut pts),
            );
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    let mut mesh = Mesh::default();
    for p in &pts {
        mesh.push_vertex(*p);
    }
    for f in faces {
        // The table is wound so that normals point outwards; check it once.
        mesh.push_triangle(f.map(|i| i as u32), 0, 0);
    }
    mesh
}

fn camera(size: u32, hfov_deg: f64) -> Intrinsics {
    Intrinsics::from_fov(size, size, hfov_deg.to_radians(), hfov_deg.to_radians())
}

fn sun(dir: Vector3<f64>) -> VisLight {
    VisLight::Natural {
        sun_dir: dir.normalize(),
        sun_irradiance_w_m2: S,
        sun_angular_radius_rad: 0.0,
        earth: None,
    }
}

/// Largest relative error of the plate's interior pixels against `ρ·E·cos θ/π`: one `f32` ulp
/// (the image is stored in `f32`; measured 1.2e-8).
const PLATE_REL_TOL: f64 = f32::EPSILON as f64;

#[test]
fn a_lambertian_plate_renders_at_rho_e_over_pi_with_the_cosine_law() {
    let mut mesh = Mesh::default();
    cuboid(&mut mesh, [-1.0, -1.0, -0.01], [1.0, 1.0, 0.0]);
    let scene = Scene::new(model(mesh));
    let view = View::look_at(
        camera(64, 40.0),
        Vector3::new(0.0, 0.0, 5.0),
        Vector3::zeros(),
        -Vector3::y(),
    );
    for sun_zenith_deg in [0.0f64, 30.0, 60.0, 80.0] {
        let z = sun_zenith_deg.to_radians();
        let light = sun(Vector3::new(z.sin(), 0.0, z.cos()));
        let img = render_vis(
            &scene,
            &view,
            &light,
            &Sampling {
                samples_per_pixel: 1,
                seed: 5,
            },
        );
        let want = RHO * S * z.cos() / std::f64::consts::PI;
        let mut worst = 0.0f64;
        let mut n = 0;
        for (r, c) in img.radiance.data().iter().zip(img.coverage.data()) {
            if *c == 1.0 {
                worst = worst.max((*r as f64 - want).abs() / want);
                n += 1;
            }
        }
        println!(
            "sun zenith {sun_zenith_deg}°: {n} px, want {want:.4} W/m²/sr, worst rel {worst:.2e}"
        );
        assert!(n > 1000, "the plate fills the view");
        assert!(worst < PLATE_REL_TOL, "{worst}");
    }
}

/// Bound on the sphere's relative shading error where `cos θ ≥ 0.5` (and the surface faces the
/// camera by more than 60°, so ½ px of jitter moves the normal little), against the true sphere
/// normal at the pixel centre: the facets of a level-6 icosphere (81,920 triangles) tilt up to
/// ≈0.3° from it. Measured 4.2e-3 (mean 6e-4); the issue asks for 1 %.
const SPHERE_REL_TOL: f64 = 5e-3;

#[test]
fn a_lambertian_sphere_follows_cos_theta() {
    let scene = Scene::new(model(icosphere(6)));
    let k = camera(128, 30.0);
    let eye = Vector3::new(0.0, 0.0, 6.0);
    let view = View::look_at(k, eye, Vector3::zeros(), -Vector3::y());
    let s = Vector3::new(0.5, 0.3, 0.8).normalize();
    // 16 samples average the shading over the pixel's footprint, which equals the value at the
    // centre to second order; the central ray is re-cast at the analytic sphere below.
    let img = render_vis(
        &scene,
        &view,
        &sun(s),
        &Sampling {
            samples_per_pixel: 16,
            seed: 0,
        },
    );
    let (mut worst, mut sum, mut n) = (0.0f64, 0.0, 0);
    let iso = view.target_from_cam.isometry();
    for y in 0..128 {
        for x in 0..128 {
            let r = img.radiance.get(x, y) as f64;
            if img.coverage.get(x, y) < 1.0 {
                continue;
            }
            let d = iso.rotation
                * Vector3::new((x as f64 - k.cx) / k.fx, (y as f64 - k.cy) / k.fy, 1.0).normalize();
            let b = eye.dot(&d);
            let disc = b * b - (eye.norm_squared() - 1.0);
            if disc <= 0.0 {
                continue;
            }
            let p = eye + d * (-b - disc.sqrt());
            let cos = p.normalize().dot(&s);
            // Away from the limb too, where half a pixel of jitter swings the normal far.
            if cos < 0.5 || p.normalize().dot(&-d) < 0.5 {
                continue;
            }
            let want = RHO * S * cos / std::f64::consts::PI;
            let rel = (r - want).abs() / want;
            worst = worst.max(rel);
            sum += rel;
            n += 1;
        }
    }
    println!(
        "sphere: {n} px with cos θ ≥ 0.5, mean rel {:.2e}, worst {worst:.2e}",
        sum / n as f64
    );
    assert!(n > 2000);
    assert!(worst < SPHERE_REL_TOL, "{worst}");
}

/// A square pole on a plate, camera straight down: the shadow's tip is at `h·tan θ` beyond the
/// pole's far edge and turns with the Sun's azimuth.
#[test]
fn shadows_move_with_the_sun() {
    let (h, half) = (1.0, 0.05);
    let mut mesh = Mesh::default();
    cuboid(&mut mesh, [-2.0, -2.0, -0.02], [2.0, 2.0, 0.0]);
    cuboid(&mut mesh, [-half, -half, 0.0], [half, half, h]);
    let scene = Scene::new(model(mesh));
    let size = 400u32;
    let k = camera(size, 40.0);
    let view = View::look_at(
        k,
        Vector3::new(0.0, 0.0, 8.0),
        Vector3::zeros(),
        -Vector3::y(),
    );
    // Metres on the plate per pixel at the image centre (plate at depth 8 m).
    let m_per_px = 8.0 / k.fx;
    for (zenith_deg, azimuth_deg) in [(30.0f64, 0.0f64), (45.0, 90.0), (60.0, 200.0)] {
        let (z, a) = (zenith_deg.to_radians(), azimuth_deg.to_radians());
        let s = Vector3::new(z.sin() * a.cos(), z.sin() * a.sin(), z.cos());
        let img = render_vis(
            &scene,
            &view,
            &sun(s),
            &Sampling {
                samples_per_pixel: 4,
                seed: 1,
            },
        );
        let lit = RHO * S * z.cos() / std::f64::consts::PI;
        // March from the pole's foot away from the Sun along the plate; the tip is where the
        // pixel turns lit.
        let away = Vector3::new(-a.cos(), -a.sin(), 0.0);
        // The far top edge casts the tip: `half` beyond the pole's axis plus `h·tan θ`.
        let want = half + h * z.tan();
        let mut tip = None;
        for step in 0..4000 {
            // Start clear of the pole's top face, which looks wider than its foot.
            let dist = 2.0 * half + step as f64 * 0.001;
            let p = away * dist;
            // Camera x is target x, camera y is target −y (y down = −y with this `down`).
            let (u, v) = (p.x / m_per_px + k.cx, -p.y / m_per_px + k.cy);
            let r = img.radiance.get(u.round() as usize, v.round() as usize) as f64;
            if r > 0.5 * lit {
                tip = Some(dist);
                break;
            }
        }
        let tip = tip.expect("the shadow ends on the plate");
        let err_px = (tip - want).abs() / m_per_px;
        println!(
            "sun zenith {zenith_deg}°, azimuth {azimuth_deg}°: tip at {tip:.4} m, half + h·tanθ = {want:.4} m ({err_px:.2} px)"
        );
        assert!(err_px < SHADOW_TIP_TOL_PX, "{err_px}");
    }
}

/// The shadow tip is found by marching in 1 mm (0.02 px) steps and reading the nearest pixel,
/// so it is good to half a pixel; measured ≤ 0.07 px.
const SHADOW_TIP_TOL_PX: f64 = 0.5;

/// A unit sphere (`levels` subdivisions) crossed by a long bar: shared edges, occlusion and
/// both windings on screen for the visibility tests.
fn sphere_and_bar(levels: usize) -> Scene {
    let mut mesh = icosphere(levels);
    cuboid(&mut mesh, [-0.4, -2.5, -0.3], [0.4, 2.5, 0.3]);
    Scene::new(model(mesh))
}

/// A square camera of `size` pixels and field of view `hfov_deg` at `eye`, looking at the
/// origin.
fn looking_at_origin(size: u32, hfov_deg: f64, eye: [f64; 3]) -> View {
    View::look_at(
        camera(size, hfov_deg),
        Vector3::from(eye),
        Vector3::zeros(),
        -Vector3::z(),
    )
}

/// Rasterised camera visibility and one hierarchy query per ray pick the same triangle for
/// every sample, up to samples that fall within `f32` rounding of a shared edge.
#[test]
fn raster_visibility_agrees_with_the_hierarchy() {
    use vistir::render::trace::{Visibility, trace_with};
    let scene = sphere_and_bar(4);
    let view = looking_at_origin(256, 30.0, [4.0, 3.0, 5.0]);
    let sampling = Sampling {
        samples_per_pixel: 4,
        seed: 9,
    };
    let id = |hit: &vistir::render::trace::SurfaceHit, _: &mut vistir::render::trace::SampleRng| {
        hit.triangle as f32
    };
    let a = trace_with(&scene, &view, &sampling, Visibility::Raster, id);
    let b = trace_with(&scene, &view, &sampling, Visibility::Bvh, id);
    let differ = a
        .radiance
        .data()
        .iter()
        .zip(b.radiance.data())
        .filter(|(x, y)| x != y)
        .count();
    let covered = a.coverage.data().iter().filter(|&&c| c > 0.0).count();
    println!("{differ} of {covered} covered pixels differ between raster and hierarchy visibility");
    assert!(covered > 10_000);
    // Only a sample within rounding of an edge shared by two triangles could differ; measured
    // 0 of 25,242, so none may.
    assert_eq!(
        differ, 0,
        "pixels whose mean triangle id differs between the two methods"
    );
}

/// The pool's threads keep their band buffers from frame to frame: a frame traced after others
/// of different sizes and sample counts on the same thread is the frame traced first, bit for
/// bit, and both are what a two-thread pool traces.
#[test]
fn kept_band_buffers_do_not_leak_between_frames() {
    use vistir::render::trace::{SampleRng, SurfaceHit, trace};
    let scene = sphere_and_bar(3);
    let near = looking_at_origin(256, 30.0, [4.0, 3.0, 5.0]);
    let far = looking_at_origin(96, 20.0, [-9.0, 2.0, 6.0]);
    let shade = |hit: &SurfaceHit, rng: &mut SampleRng| hit.triangle as f32 + rng.uniform() as f32;
    let sampling = |n| Sampling {
        samples_per_pixel: n,
        seed: 5,
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (first, again) = one.install(|| {
        let first = trace(&scene, &near, &sampling(4), shade);
        trace(&scene, &far, &sampling(9), shade);
        trace(&scene, &near, &sampling(1), shade);
        (first, trace(&scene, &near, &sampling(4), shade))
    });
    assert!(first.coverage.data().iter().filter(|&&c| c > 0.0).count() > 10_000);
    assert!(
        first == again,
        "a frame changed after other frames ran on the thread"
    );
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    assert!(two.install(|| trace(&scene, &near, &sampling(4), shade)) == first);
}
