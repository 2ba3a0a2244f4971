//! Demo scenes built in code, shared by the examples, the tests and the benchmarks.

use bevy::asset::RenderAssetUsages;
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
/// Runs a spawner of this module's shape (`Commands` and the mesh and material stores, as
/// [`CornellBox::spawn`] and [`VeachMis::spawn`] take) straight on a world and applies its
/// commands, for headless apps set up outside systems. Returns what the spawner returns.
pub fn spawn_in<R>(
    world: &mut World,
    spawn: impl FnOnce(&mut Commands, &mut Assets<Mesh>, &mut Assets<StandardMaterial>) -> R,
) -> R {
    world.resource_scope(|world, mut meshes: Mut<Assets<Mesh>>| {
        world.resource_scope(|world, mut materials: Mut<Assets<StandardMaterial>>| {
            let mut queue = bevy::ecs::world::CommandQueue::default();
            let mut commands = Commands::new(&mut queue, world);
            let result = spawn(&mut commands, &mut meshes, &mut materials);
            queue.apply(world);
            result
        })
    })
}

/// The Cornell box as measured by the Cornell Program of Computer Graphics ("Cornell Box Data",
/// graphics.cornell.edu/online/box/data.html), in metres: five walls, the ceiling light and two
/// blocks, with the camera of the published data. The RGB reflectances and light radiance are
/// those of the Mitsuba 3 RGB version of the same scene (`mitsuba-data`, `scenes/cbox`), so
/// that the two renderers can be compared on one input. The blocks are white, as measured.
pub struct CornellBox;

/// Published vertices in millimetres; each quad is listed counter-clockwise as published.
const FLOOR: [[f32; 3]; 4] = [
    [552.8, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 559.2],
    [549.6, 0.0, 559.2],
];
const CEILING: [[f32; 3]; 4] = [
    [556.0, 548.8, 0.0],
    [556.0, 548.8, 559.2],
    [0.0, 548.8, 559.2],
    [0.0, 548.8, 0.0],
];
const BACK: [[f32; 3]; 4] = [
    [549.6, 0.0, 559.2],
    [0.0, 0.0, 559.2],
    [0.0, 548.8, 559.2],
    [556.0, 548.8, 559.2],
];
const GREEN_WALL: [[f32; 3]; 4] = [
    [0.0, 0.0, 559.2],
    [0.0, 0.0, 0.0],
    [0.0, 548.8, 0.0],
    [0.0, 548.8, 559.2],
];
const RED_WALL: [[f32; 3]; 4] = [
    [552.8, 0.0, 0.0],
    [549.6, 0.0, 559.2],
    [556.0, 548.8, 559.2],
    [556.0, 548.8, 0.0],
];
/// The light, 0.5 mm below the ceiling as in Mitsuba's version, so the two never coincide.
const LIGHT: [[f32; 3]; 4] = [
    [343.0, 548.3, 227.0],
    [343.0, 548.3, 332.0],
    [213.0, 548.3, 332.0],
    [213.0, 548.3, 227.0],
];
const SHORT_BLOCK_TOP: [[f32; 2]; 4] =
    [[130.0, 65.0], [82.0, 225.0], [240.0, 272.0], [290.0, 114.0]];
const SHORT_BLOCK_HEIGHT: f32 = 165.0;
const TALL_BLOCK_TOP: [[f32; 2]; 4] = [
    [423.0, 247.0],
    [265.0, 296.0],
    [314.0, 456.0],
    [472.0, 406.0],
];
const TALL_BLOCK_HEIGHT: f32 = 330.0;

impl CornellBox {
    /// Linear RGB reflectance of the white surfaces.
    pub const WHITE: Color = Color::linear_rgb(0.885809, 0.698859, 0.666422);
    pub const RED: Color = Color::linear_rgb(0.570068, 0.0430135, 0.0443706);
    pub const GREEN: Color = Color::linear_rgb(0.105421, 0.37798, 0.076425);
    /// Radiance of the light in nits (cd/m²), per channel.
    pub const LIGHT_RADIANCE: LinearRgba = LinearRgba::rgb(18.387, 10.9873, 2.75357);
    /// Vertical field of view of the published camera.
    pub const FOV_Y_DEGREES: f32 = 39.3077;

    /// The published camera: at (278, 273, −800) mm looking down +z.
    pub fn camera_transform() -> Transform {
        Transform::from_xyz(0.278, 0.273, -0.8).looking_at(Vec3::new(0.278, 0.273, 0.0), Vec3::Y)
    }

    pub fn projection() -> Projection {
        Projection::Perspective(PerspectiveProjection {
            fov: Self::FOV_Y_DEGREES.to_radians(),
            near: 0.01,
            ..default()
        })
    }

    /// [`CornellBox::spawn`] straight into a world, for headless apps set up outside systems.
    pub fn spawn_in(world: &mut World) -> Vec<Entity> {
        spawn_in(world, CornellBox::spawn)
    }

    /// Spawns the box's meshes (and nothing else: no camera, no raster light). Returns the
    /// entities in the order floor, ceiling, back, green wall, red wall, light, short block,
    /// tall block.
    pub fn spawn(
        commands: &mut Commands,
        meshes: &mut Assets<Mesh>,
        materials: &mut Assets<StandardMaterial>,
    ) -> Vec<Entity> {
        let surface = |color: Color| StandardMaterial {
            base_color: color,
            perceptual_roughness: 1.0,
            // Reflectance 0 makes Bevy's raster specular vanish, matching the pure Lambert walls.
            reflectance: 0.0,
            double_sided: true,
            cull_mode: None,
            ..default()
        };
        let white = materials.add(surface(Self::WHITE));
        let red = materials.add(surface(Self::RED));
        let green = materials.add(surface(Self::GREEN));
        let light = materials.add(StandardMaterial {
            emissive: Self::LIGHT_RADIANCE,
            ..surface(Color::BLACK)
        });
        let centre = Vec3::new(278.0, 274.4, 279.6);
        let mut spawn = |quads: Vec<[Vec3; 4]>,
                         outward_from: Option<Vec3>,
                         material: &Handle<StandardMaterial>| {
            let mesh = quads_mesh(&quads, |q| match outward_from {
                // Walls face the box's centre; blocks face away from their own.
                None => centre - q,
                Some(c) => q - c,
            });
            commands
                .spawn((
                    Mesh3d(meshes.add(mesh)),
                    MeshMaterial3d(material.clone()),
                    Transform::default(),
                ))
                .id()
        };
        let quad = |q: [[f32; 3]; 4]| q.map(Vec3::from);
        let mut entities = vec![
            spawn(vec![quad(FLOOR)], None, &white),
            spawn(vec![quad(CEILING)], None, &white),
            spawn(vec![quad(BACK)], None, &white),
            spawn(vec![quad(GREEN_WALL)], None, &green),
            spawn(vec![quad(RED_WALL)], None, &red),
            spawn(vec![quad(LIGHT)], None, &light),
        ];
        for (top, height) in [
            (SHORT_BLOCK_TOP, SHORT_BLOCK_HEIGHT),
            (TALL_BLOCK_TOP, TALL_BLOCK_HEIGHT),
        ] {
            let (quads, centre) = block(top, height);
            entities.push(spawn(quads, Some(centre), &white));
        }
        entities
    }
}

/// A dark stage lit by one of each local light Bevy has, so that raster and the tracer can be
/// compared light by light: a `RectLight` soft box (its shape shows in the lacquered sphere), a
/// `SpotLight` with a soft edge and a small `PointLight` with a radius (a sphere light) behind
/// the spheres. Seen best with `Exposure::BLENDER`.
pub struct LightsStage;

impl LightsStage {
    /// The point the demo's camera looks at and turns around.
    pub const FOCUS: Vec3 = Vec3::new(0.0, 0.55, -0.4);

    /// The demo's camera.
    pub fn camera_transform() -> Transform {
        Transform::from_xyz(0.0, 1.7, 4.4).looking_at(Self::FOCUS, Vec3::Y)
    }

    /// Spawns the stage's meshes and its three lights (no camera). Returns the lights: the
    /// rect light, the spot light and the point light.
    pub fn spawn(
        commands: &mut Commands,
        meshes: &mut Assets<Mesh>,
        materials: &mut Assets<StandardMaterial>,
    ) -> [Entity; 3] {
        let mut material = |base_color: Color, metallic: f32, perceptual_roughness: f32| {
            materials.add(StandardMaterial {
                base_color,
                metallic,
                perceptual_roughness,
                ..default()
            })
        };
        let floor = material(Color::srgb(0.55, 0.55, 0.58), 0.0, 0.5);
        let wall = material(Color::srgb(0.7, 0.68, 0.64), 0.0, 0.9);
        // Black lacquer rather than chrome: it mirrors the lights as sharply, but a chrome ball
        // throws caustics that light sampling cannot find, which stay grainy for thousands of samples.
        let lacquer = material(Color::srgb(0.02, 0.02, 0.025), 0.0, 0.06);
        let white = material(Color::srgb(0.85, 0.85, 0.85), 0.0, 0.5);
        let red = material(Color::srgb(0.75, 0.12, 0.1), 0.0, 0.7);
        let copper = material(Color::srgb(0.95, 0.64, 0.54), 1.0, 0.4);
        commands.spawn((
            Mesh3d(meshes.add(Plane3d::new(Vec3::Y, Vec2::splat(6.0)).mesh().build())),
            MeshMaterial3d(floor),
        ));
        commands.spawn((
            Mesh3d(meshes.add(Plane3d::new(Vec3::Z, Vec2::new(6.0, 3.0)).mesh().build())),
            MeshMaterial3d(wall),
            Transform::from_xyz(0.0, 3.0, -2.0),
        ));
        let sphere = meshes.add(Sphere::new(0.5).mesh().uv(96, 48));
        commands.spawn((
            Mesh3d(sphere.clone()),
            MeshMaterial3d(lacquer),
            Transform::from_xyz(-0.1, 0.5, -0.2),
        ));
        commands.spawn((
            Mesh3d(sphere),
            MeshMaterial3d(white),
            Transform::from_xyz(-1.35, 0.5, -0.7),
        ));
        commands.spawn((
            Mesh3d(meshes.add(Cuboid::new(0.7, 0.9, 0.7).mesh().build())),
            MeshMaterial3d(red),
            Transform::from_xyz(1.25, 0.45, -0.6).with_rotation(Quat::from_rotation_y(0.6)),
        ));
        commands.spawn((
            Mesh3d(meshes.add(Torus::new(0.12, 0.3).mesh().build())),
            MeshMaterial3d(copper),
            Transform::from_xyz(0.95, 0.12, 0.55).with_rotation(Quat::from_rotation_y(0.3)),
        ));

        // A RectLight shines along its local −Z, which `looking_at` points at the target.
        let rect = commands.spawn((
            RectLight {
                color: Color::srgb(1.0, 0.93, 0.82),
                intensity: 150_000.0,
                width: 1.6,
                height: 0.6,
                range: 12.0,
            },
            Transform::from_xyz(-1.8, 2.6, 1.6).looking_at(Vec3::new(-0.4, 0.0, -0.4), Vec3::Y),
        ));
        let rect = rect.id();
        let spot = commands.spawn((
            SpotLight {
                color: Color::srgb(0.6, 0.75, 1.0),
                intensity: 1_000_000.0,
                range: 12.0,
                inner_angle: 0.22,
                outer_angle: 0.34,
                shadow_maps_enabled: true,
                ..default()
            },
            Transform::from_xyz(2.6, 3.2, 1.4).looking_at(Vec3::new(1.1, 0.0, -0.5), Vec3::Y),
        ));
        let spot = spot.id();
        let point = commands.spawn((
            PointLight {
                color: Color::srgb(1.0, 0.55, 0.2),
                intensity: 60_000.0,
                range: 8.0,
                radius: 0.1,
                shadow_maps_enabled: true,
                ..default()
            },
            Transform::from_xyz(-0.65, 0.55, -1.45),
        ));
        [rect, spot, point.id()]
    }
}

/// Veach's multiple-importance-sampling scene (Veach 1997, "Robust Monte Carlo Methods for Light
/// Transport Simulation", fig. 9.2): four glossy plates of rising roughness, each tilted to
/// reflect a row of four spherical lights towards the camera, the lights of rising radius and
/// equal power. The lights' centres, radii and radiances and the camera are those of the
/// Mitsuba scene modelled on the thesis (after Steve Marschner's version); the plates, given
/// there as meshes, are built here from the description: 8 m wide, 1 m deep, one behind and
/// above the other, each tilted so the mirror direction of the camera ray through its centre
/// meets the lights' row. GGX α of the plates: 0.005, 0.02, 0.05, 0.1.
pub struct VeachMis;

impl VeachMis {
    /// Light centres (x, 0, 0), radii and radiances (nits). Radiance scales with 1 / radius²,
    /// so every light emits the same power.
    pub const LIGHTS: [(f32, f32, f32); 4] = [
        (-3.75, 0.033_33, 901.803),
        (-1.25, 0.1, 100.0),
        (1.25, 0.3, 11.1111),
        (3.75, 0.9, 1.234_57),
    ];
    /// GGX α of the plates, nearest the camera first.
    pub const PLATE_ALPHAS: [f32; 4] = [0.005, 0.02, 0.05, 0.1];
    /// Plate centres (y, z), nearest the camera first.
    pub const PLATE_CENTRES: [(f32, f32); 4] =
        [(-2.08, 7.0), (-1.99, 5.6), (-1.82, 4.2), (-1.5, 2.8)];
    pub const CAMERA: Vec3 = Vec3::new(0.0, 2.0, 15.0);
    pub const TARGET: Vec3 = Vec3::new(0.0, -2.0, 2.5);
    pub const FOV_Y_DEGREES: f32 = 28.0;

    pub fn camera_transform() -> Transform {
        Transform::from_translation(Self::CAMERA).looking_at(Self::TARGET, Vec3::Y)
    }

    pub fn projection() -> Projection {
        Projection::Perspective(PerspectiveProjection {
            fov: Self::FOV_Y_DEGREES.to_radians(),
            ..default()
        })
    }

    /// The unit normal of plate `i`: halfway between the directions to the camera and to the
    /// lights' row, so the row's reflection crosses the plate's centre.
    pub fn plate_normal(i: usize) -> Vec3 {
        let (y, z) = Self::PLATE_CENTRES[i];
        let c = Vec3::new(0.0, y, z);
        ((Self::CAMERA - c).normalize() + (Vec3::ZERO - c).normalize()).normalize()
    }

    /// The four lights as Bevy sphere lights (`PointLight` with a radius) that look like the
    /// emissive spheres of [`VeachMis::spawn`]: the tracer gives a sphere of intensity I candela
    /// the radiance I / (π r²) (`lights.wgsl`), and Bevy's I is lumens / 4π, so L nits over a
    /// sphere of radius r take 4π² r² L lumens. Unlike the meshes they do not occlude, and camera
    /// rays do not see them, as in raster.
    pub fn sphere_lights() -> [(PointLight, Transform); 4] {
        Self::LIGHTS.map(|(x, radius, radiance)| {
            (
                PointLight {
                    intensity: 4.0 * std::f32::consts::PI.powi(2) * radius * radius * radiance,
                    radius,
                    shadow_maps_enabled: false,
                    ..default()
                },
                Transform::from_xyz(x, 0.0, 0.0),
            )
        })
    }

    /// Spawns the plates (blue-grey metal, as Mitsuba's), the lights (black diffuse spheres that
    /// emit) and a diffuse floor. Returns the plates, nearest first, then the lights.
    pub fn spawn(
        commands: &mut Commands,
        meshes: &mut Assets<Mesh>,
        materials: &mut Assets<StandardMaterial>,
    ) -> Vec<Entity> {
        let mut entities = Self::spawn_plates(commands, meshes, materials);
        for (x, radius, radiance) in Self::LIGHTS {
            let material = materials.add(StandardMaterial {
                base_color: Color::BLACK,
                emissive: LinearRgba::rgb(radiance, radiance, radiance),
                reflectance: 0.0,
                ..default()
            });
            entities.push(
                commands
                    .spawn((
                        Mesh3d(meshes.add(Sphere::new(radius).mesh().ico(4).unwrap())),
                        MeshMaterial3d(material),
                        Transform::from_xyz(x, 0.0, 0.0),
                    ))
                    .id(),
            );
        }
        Self::spawn_floor(commands, meshes, materials);
        entities
    }

    /// [`VeachMis::spawn`] with [`VeachMis::sphere_lights`] in place of the emissive spheres.
    /// Returns the plates, nearest first, then the lights.
    pub fn spawn_with_sphere_lights(
        commands: &mut Commands,
        meshes: &mut Assets<Mesh>,
        materials: &mut Assets<StandardMaterial>,
    ) -> Vec<Entity> {
        let mut entities = Self::spawn_plates(commands, meshes, materials);
        Self::spawn_floor(commands, meshes, materials);
        entities.extend(Self::sphere_lights().map(|light| commands.spawn(light).id()));
        entities
    }

    fn spawn_plates(
        commands: &mut Commands,
        meshes: &mut Assets<Mesh>,
        materials: &mut Assets<StandardMaterial>,
    ) -> Vec<Entity> {
        let mut entities = Vec::new();
        let plate = meshes.add(Cuboid::new(8.0, 0.02, 1.0).mesh().build());
        for (i, &alpha) in Self::PLATE_ALPHAS.iter().enumerate() {
            let (y, z) = Self::PLATE_CENTRES[i];
            let material = materials.add(StandardMaterial {
                base_color: Color::linear_rgb(0.6, 0.8, 1.0),
                metallic: 1.0,
                perceptual_roughness: alpha.sqrt(),
                ..default()
            });
            let rotation = Quat::from_rotation_arc(Vec3::Y, Self::plate_normal(i));
            entities.push(
                commands
                    .spawn((
                        Mesh3d(plate.clone()),
                        MeshMaterial3d(material),
                        Transform::from_xyz(0.0, y, z).with_rotation(rotation),
                    ))
                    .id(),
            );
        }
        entities
    }

    fn spawn_floor(
        commands: &mut Commands,
        meshes: &mut Assets<Mesh>,
        materials: &mut Assets<StandardMaterial>,
    ) {
        commands.spawn((
            Mesh3d(meshes.add(Plane3d::new(Vec3::Y, Vec2::new(20.0, 20.0)).mesh().build())),
            MeshMaterial3d(materials.add(StandardMaterial {
                base_color: Color::linear_rgb(0.4, 0.5, 0.4),
                perceptual_roughness: 1.0,
                reflectance: 0.0,
                ..default()
            })),
            Transform::from_xyz(0.0, -4.2, 4.0),
        ));
    }
}

/// The top and four sides of a block standing on the floor.
fn block(top: [[f32; 2]; 4], height: f32) -> (Vec<[Vec3; 4]>, Vec3) {
    let up = top.map(|[x, z]| Vec3::new(x, height, z));
    let down = top.map(|[x, z]| Vec3::new(x, 0.0, z));
    let mut quads = vec![up];
    for i in 0..4 {
        let j = (i + 1) % 4;
        quads.push([down[i], down[j], up[j], up[i]]);
    }
    let centre = up.iter().sum::<Vec3>() / 4.0 - Vec3::Y * height / 2.0;
    (quads, centre)
}

/// A mesh of flat quads given in millimetres, in metres, each with its own four vertices so that
/// the normals stay flat. `outward(p)` gives the side the normal must face for a quad at `p`.
fn quads_mesh(quads: &[[Vec3; 4]], outward: impl Fn(Vec3) -> Vec3) -> Mesh {
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut uvs = Vec::new();
    let mut indices = Vec::new();
    for q in quads {
        let q = q.map(|p| p * 1e-3);
        let centre = (q[0] + q[1] + q[2] + q[3]) / 4.0;
        let mut n = (q[1] - q[0]).cross(q[2] - q[0]).normalize();
        let flip = n.dot(outward(centre * 1e3)) < 0.0;
        if flip {
            n = -n;
        }
        let base = positions.len() as u32;
        positions.extend(q.map(|p| p.to_array()));
        normals.extend([n.to_array(); 4]);
        uvs.extend([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
        // Wind counter-clockwise around the normal, as Bevy's raster expects.
        let tris = if flip {
            [0, 2, 1, 0, 3, 2]
        } else {
            [0, 1, 2, 0, 2, 3]
        };
        indices.extend(tris.map(|i| base + i));
    }
    Mesh::new(
        PrimitiveTopology::TriangleList,
        RenderAssetUsages::default(),
    )
    .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
    .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, normals)
    .with_inserted_attribute(Mesh::ATTRIBUTE_UV_0, uvs)
    .with_inserted_indices(Indices::U32(indices))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::mesh::MeshGeometry;

    #[test]
    fn quads_face_the_requested_side_and_wind_with_their_normals() {
        let centre = Vec3::new(278.0, 274.4, 279.6);
        let mesh = quads_mesh(&[FLOOR.map(Vec3::from), CEILING.map(Vec3::from)], |q| {
            centre - q
        });
        let g = MeshGeometry::from_mesh(&mesh).unwrap();
        assert_eq!(g.normals[0], Vec3::Y, "the floor faces up");
        assert_eq!(g.normals[4], Vec3::NEG_Y, "the ceiling faces down");
        for t in &g.triangles {
            let [a, b, c] = t.map(|i| g.positions[i as usize]);
            let winding = (b - a).cross(c - a);
            assert!(winding.dot(g.normals[t[0] as usize]) > 0.0);
        }
        let (quads, _) = block(SHORT_BLOCK_TOP, SHORT_BLOCK_HEIGHT);
        assert_eq!(quads.len(), 5);
    }
}
