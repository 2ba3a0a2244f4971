//! Bevy's point, spot, directional and rect lights as the shader's punctual light block, with
//! their units converted as raster converts them.

use crate::gpu_types::{
    GpuPunctualLight, GpuPunctualLights, LIGHT_KIND_DIRECTIONAL, LIGHT_KIND_POINT, LIGHT_KIND_RECT,
    LIGHT_KIND_SPOT, MAX_PUNCTUAL_LIGHTS,
};
use crate::maths::luminance;
use crate::settings::SunDisc;
use bevy::light::RectLight;
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::{
    Extract,
    render_resource::{Buffer, BufferInitDescriptor, BufferUsages},
    renderer::RenderDevice,
};

/// Bevy's photometric units as its raster uses them (`bevy_pbr` `render/light.rs`): a point or
/// spot light of Φ lumens has intensity Φ / 4π candela in every direction (a spot light is not
/// brightened by narrowing its cone), and `range` fades it out smoothly (`getRangeFalloff`).
fn lumens_to_candela(lumens: f32) -> f32 {
    lumens / (4.0 * std::f32::consts::PI)
}

/// Linear RGB times `intensity`, or why a light with this colour and intensity cannot be traced.
fn radiant(color: Color, intensity: f32, unit: &str) -> Result<Vec3, String> {
    if !(intensity.is_finite() && intensity >= 0.0) {
        return Err(format!(
            "intensity {intensity} {unit} is not finite and non-negative"
        ));
    }
    let c = color.to_linear();
    let c = Vec3::new(c.red, c.green, c.blue);
    if !c.is_finite() {
        return Err(format!("colour {c} is not finite"));
    }
    // Out-of-gamut colours (from Oklab or Oklch, say) can have slightly negative linear
    // channels; a light cannot emit negative light.
    let v = c.max(Vec3::ZERO) * intensity;
    if !v.is_finite() {
        return Err(format!("intensity {intensity} {unit} overflows"));
    }
    Ok(v)
}

/// The transform's affine part, or why a light placed by it cannot be traced (Bevy's own
/// `forward()` would normalise a zero vector, and NaN would reach every pixel).
fn affine(transform: &GlobalTransform) -> Result<bevy::math::Affine3A, String> {
    let a = transform.affine();
    if a.is_finite() {
        Ok(a)
    } else {
        Err("its transform is not finite".to_string())
    }
}

/// Where the transform's local `axis` points, as a unit vector.
fn unit_axis(affine: &bevy::math::Affine3A, axis: Vec3) -> Result<Vec3, String> {
    (affine.matrix3 * axis)
        .try_normalize()
        .ok_or_else(|| format!("its transform has no direction along local {axis}"))
}

/// Bevy's raster stores 1 / range², so a negative range acts as its magnitude, an infinite one
/// never fades (0 here: no window) and a zero one lights nothing.
fn inverse_range_squared(range: f32) -> Result<f32, String> {
    if range.is_nan() || range == 0.0 {
        return Err(format!("range {range} lights nothing"));
    }
    Ok((1.0 / (range * range)).min(f32::MAX))
}

/// A negative radius is a point, as 0 is.
fn radius(radius: f32) -> Result<f32, String> {
    if radius.is_finite() {
        Ok(radius.max(0.0))
    } else {
        Err(format!("radius {radius} is not finite"))
    }
}

/// The GPU form of a point light at `transform`, or why it cannot be traced.
pub fn point_light(
    light: &PointLight,
    transform: &GlobalTransform,
) -> Result<GpuPunctualLight, String> {
    let a = affine(transform)?;
    Ok(GpuPunctualLight {
        position: a.translation.to_array(),
        kind: LIGHT_KIND_POINT,
        intensity: (radiant(light.color, lumens_to_candela(light.intensity), "cd")?).to_array(),
        radius: radius(light.radius)?,
        inverse_range_squared: inverse_range_squared(light.range)?,
        ..default()
    })
}

/// The GPU form of a spot light: Bevy's cone falloff saturate(cos·scale + offset)², with
/// scale = 1 / (cos inner − cos outer) and offset = −cos outer · scale.
pub fn spot_light(
    light: &SpotLight,
    transform: &GlobalTransform,
) -> Result<GpuPunctualLight, String> {
    let a = affine(transform)?;
    if !(light.inner_angle.is_finite() && light.outer_angle.is_finite()) {
        return Err(format!(
            "cone angles {} and {} are not finite",
            light.inner_angle, light.outer_angle
        ));
    }
    let cos_outer = light.outer_angle.cos();
    let scale = 1.0 / (light.inner_angle.cos() - cos_outer).max(1e-4);
    Ok(GpuPunctualLight {
        position: a.translation.to_array(),
        kind: LIGHT_KIND_SPOT,
        intensity: (radiant(light.color, lumens_to_candela(light.intensity), "cd")?).to_array(),
        radius: radius(light.radius)?,
        direction: unit_axis(&a, Vec3::NEG_Z)?.to_array(),
        inverse_range_squared: inverse_range_squared(light.range)?,
        spot_scale: scale,
        spot_offset: -cos_outer * scale,
        ..default()
    })
}

/// The GPU form of a directional light (illuminance in lux), shining along the transform's
/// forward axis, optionally spread into a sun disc.
pub fn directional_light(
    light: &DirectionalLight,
    transform: &GlobalTransform,
    disc: Option<&SunDisc>,
) -> Result<GpuPunctualLight, String> {
    let a = affine(transform)?;
    let diameter = disc.map_or(0.0, |d| d.angular_diameter);
    if diameter.is_nan() {
        return Err("its sun disc's diameter is NaN".to_string());
    }
    // 1 − cos(θ/2) = 2 sin²(θ/4), which keeps precision for discs of a fraction of a degree.
    let half = diameter.clamp(0.0, std::f32::consts::PI) / 2.0;
    let one_minus_cos = 2.0 * (half / 2.0).sin().powi(2);
    Ok(GpuPunctualLight {
        kind: LIGHT_KIND_DIRECTIONAL,
        intensity: (radiant(light.color, light.illuminance, "lx")?).to_array(),
        direction: unit_axis(&a, Vec3::Z)?.to_array(),
        one_minus_cos_angular_radius: one_minus_cos,
        ..default()
    })
}

/// The GPU form of a rect light: a one-sided Lambertian rectangle in the transform's local XY
/// plane, emitting towards local −Z. Φ lumens over area A give radiance Φ / (π A) nits, as
/// Bevy's raster converts it (`bevy_pbr` `render/light.rs`, `ExtractedRectLight`), with the
/// transform's scale stretching the rectangle; the range window is measured from its centre,
/// as raster measures it.
pub(crate) fn rect_light(
    light: &RectLight,
    transform: &GlobalTransform,
) -> Result<GpuPunctualLight, String> {
    let a = affine(transform)?;
    let (w, h) = (light.width, light.height);
    if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
        return Err(format!("size {w} × {h} is not finite and positive"));
    }
    let half_width = Vec3::from(a.matrix3.x_axis) * (w / 2.0);
    let half_height = Vec3::from(a.matrix3.y_axis) * (h / 2.0);
    // cross(up, right) is local −Z; its length is a quarter of the (parallelogram's) area.
    let quarter = half_height.cross(half_width);
    let Some(normal) = quarter.try_normalize() else {
        return Err("its transform flattens the rectangle to nothing".to_string());
    };
    let area = 4.0 * quarter.length();
    // Below this, f32 loses the rectangle: its sampled densities and hit test underflow.
    if area < 1e-10 {
        return Err(format!("its area, {area} m², is too small to sample"));
    }
    let radiance = radiant(light.color, light.intensity, "lm")? / (std::f32::consts::PI * area);
    if !radiance.is_finite() {
        return Err(format!(
            "intensity {} lm over area {area} overflows",
            light.intensity
        ));
    }
    if light.range.is_nan() {
        return Err("range NaN lights nothing".to_string());
    }
    // Raster's rect lights clamp the range to 1 cm (`rect_light` in `pbr_lighting.wgsl`), so a
    // zero range still lights its first 10 cm there.
    let inverse_range_squared = 1.0 / (light.range * light.range).max(1e-4);
    Ok(GpuPunctualLight {
        position: a.translation.to_array(),
        kind: LIGHT_KIND_RECT,
        intensity: radiance.to_array(),
        direction: normal.to_array(),
        inverse_range_squared,
        half_width: half_width.to_array(),
        half_height: half_height.to_array(),
        area,
        ..default()
    })
}

/// A rough emitted power in lumens, to choose which lights to keep when there are too many.
fn power(light: &GpuPunctualLight) -> f32 {
    let y = luminance(Vec3::from(light.intensity));
    match light.kind {
        // Directional lights light everything: keep them first.
        LIGHT_KIND_DIRECTIONAL => f32::INFINITY,
        LIGHT_KIND_RECT => y * std::f32::consts::PI * light.area,
        _ => y * 4.0 * std::f32::consts::PI,
    }
}

/// Visible Bevy lights, in a stable order (by entity), with the brightest kept when there are
/// more than the shader holds.
#[derive(Resource, Default, Clone, PartialEq, Debug)]
pub(crate) struct ExtractedLights {
    pub lights: Vec<GpuPunctualLight>,
    /// Incremented whenever `lights` changes.
    pub generation: u64,
    warned_overflow: bool,
    /// Why each light that cannot be traced is skipped; a reason is warned when it first appears.
    skipped: HashMap<Entity, String>,
}

type LightQuery<'w, 's, L, X = ()> = Query<
    'w,
    's,
    (
        Entity,
        &'static L,
        &'static GlobalTransform,
        Option<&'static InheritedVisibility>,
        X,
    ),
>;

/// Copies Bevy's lights each frame; a few dozen at most, so comparing the whole list is cheaper
/// than tracking each component's changes. A light with a bad value (a NaN, a zero-scale
/// transform, a zero range) is skipped with a warning that names it; a black one is skipped
/// quietly, since it lights nothing.
pub(crate) fn extract_punctual_lights(
    mut extracted: ResMut<ExtractedLights>,
    points: Extract<LightQuery<PointLight>>,
    spots: Extract<LightQuery<SpotLight>>,
    directionals: Extract<LightQuery<DirectionalLight, Option<&'static SunDisc>>>,
    rects: Extract<LightQuery<RectLight>>,
) {
    let visible = |v: Option<&InheritedVisibility>| v.is_none_or(|v| v.get());
    let mut lights: Vec<(Entity, GpuPunctualLight)> = Vec::new();
    let mut skipped = HashMap::new();
    let mut add = |entity: Entity, kind: &str, light: Result<GpuPunctualLight, String>| match light
    {
        Ok(l) if l.intensity != [0.0; 3] => lights.push((entity, l)),
        Ok(_) => {}
        Err(why) => {
            skipped.insert(entity, format!("{kind} {entity}: {why}"));
        }
    };
    for (e, l, t, v, _) in &points {
        if visible(v) {
            add(e, "PointLight", point_light(l, t));
        }
    }
    for (e, l, t, v, _) in &spots {
        if visible(v) {
            add(e, "SpotLight", spot_light(l, t));
        }
    }
    for (e, l, t, v, disc) in &directionals {
        if visible(v) {
            add(e, "DirectionalLight", directional_light(l, t, disc));
        }
    }
    for (e, l, t, v, _) in &rects {
        if visible(v) {
            add(e, "RectLight", rect_light(l, t));
        }
    }
    for (entity, why) in &skipped {
        if extracted.skipped.get(entity) != Some(why) {
            warn!("path tracer: not tracing {why}");
        }
    }
    extracted.skipped = skipped;
    lights.sort_by_key(|(e, _)| *e);
    if lights.len() > MAX_PUNCTUAL_LIGHTS {
        lights.sort_by(|a, b| power(&b.1).total_cmp(&power(&a.1)));
        let dropped: Vec<String> = lights[MAX_PUNCTUAL_LIGHTS..]
            .iter()
            .map(|(e, _)| e.to_string())
            .collect();
        if !extracted.warned_overflow {
            warn!(
                "path tracer: {} lights exceed the {MAX_PUNCTUAL_LIGHTS} it traces; dropping the \
                 dimmest: {}",
                dropped.len(),
                dropped.join(", ")
            );
            extracted.warned_overflow = true;
        }
        lights.truncate(MAX_PUNCTUAL_LIGHTS);
        lights.sort_by_key(|(e, _)| *e);
    }
    let lights: Vec<GpuPunctualLight> = lights.into_iter().map(|(_, l)| l).collect();
    if lights != extracted.lights {
        extracted.lights = lights;
        extracted.generation += 1;
    }
}

/// The punctual light block on the GPU (binding 8 of the scene bind group), written again when
/// the extracted lights change.
#[derive(Default)]
pub(crate) struct PunctualLightBuffer {
    pub buffer: Option<Buffer>,
    /// Bevy lights in the block.
    pub count: u32,
    generation: Option<u64>,
}

impl PunctualLightBuffer {
    /// Uploads the lights if they changed; returns whether they did.
    pub(crate) fn update(&mut self, device: &RenderDevice, lights: &ExtractedLights) -> bool {
        if self.generation == Some(lights.generation) {
            return false;
        }
        let mut block = GpuPunctualLights {
            count: lights.lights.len() as u32,
            ..Default::default()
        };
        block.lights[..lights.lights.len()].copy_from_slice(&lights.lights);
        self.buffer = Some(device.create_buffer_with_data(&BufferInitDescriptor {
            label: Some("path_tracer_punctual_lights"),
            contents: bytemuck::bytes_of(&block),
            usage: BufferUsages::UNIFORM,
        }));
        self.generation = Some(lights.generation);
        self.count = block.count;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bevy_units_convert_as_raster_does() {
        let t = GlobalTransform::from(
            Transform::from_xyz(1.0, 2.0, 3.0).looking_to(Vec3::NEG_Y, Vec3::X),
        );
        let p = point_light(
            &PointLight {
                intensity: 4.0 * std::f32::consts::PI,
                range: 2.0,
                ..default()
            },
            &t,
        )
        .unwrap();
        assert_eq!(p.position, [1.0, 2.0, 3.0]);
        assert!((p.intensity[0] - 1.0).abs() < 1e-6, "4π lm is 1 cd");
        assert_eq!(p.inverse_range_squared, 0.25);
        let s = spot_light(
            &SpotLight {
                inner_angle: 0.2,
                outer_angle: 0.5,
                ..default()
            },
            &t,
        )
        .unwrap();
        assert!((Vec3::from(s.direction) - Vec3::NEG_Y).length() < 1e-6);
        // Full intensity inside the inner cone, none outside the outer one.
        let falloff = |cos: f32| (cos * s.spot_scale + s.spot_offset).clamp(0.0, 1.0);
        assert_eq!(falloff(0.2f32.cos()), 1.0);
        assert_eq!(falloff(0.5f32.cos()), 0.0);
        let d = directional_light(
            &DirectionalLight {
                illuminance: 1000.0,
                ..default()
            },
            &t,
            Some(&SunDisc {
                angular_diameter: 0.01,
            }),
        )
        .unwrap();
        assert!(
            (Vec3::from(d.direction) - Vec3::Y).length() < 1e-6,
            "towards the light"
        );
        let expected = 1.0 - (0.005f64).cos();
        assert!(((d.one_minus_cos_angular_radius as f64 - expected) / expected).abs() < 1e-4);
    }

    #[test]
    fn rect_lights_take_raster_units_and_the_transform_scale() {
        // Local −Z points down; the scale doubles the width.
        let t = GlobalTransform::from(
            Transform::from_xyz(0.0, 2.0, 0.0)
                .with_rotation(Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2))
                .with_scale(Vec3::new(2.0, 1.0, 1.0)),
        );
        let light = RectLight {
            intensity: 6.0 * std::f32::consts::PI,
            width: 1.5,
            height: 1.0,
            range: -4.0,
            ..default()
        };
        let r = rect_light(&light, &t).unwrap();
        assert_eq!(r.kind, LIGHT_KIND_RECT);
        assert!((Vec3::from(r.direction) - Vec3::NEG_Y).length() < 1e-6);
        assert!((Vec3::from(r.half_width) - Vec3::new(1.5, 0.0, 0.0)).length() < 1e-6);
        assert!((Vec3::from(r.half_height) - Vec3::new(0.0, 0.0, -0.5)).length() < 1e-6);
        assert!((r.area - 3.0).abs() < 1e-5, "{}", r.area);
        // Φ / (π A) with A = 3 × 1: 2 nits.
        assert!((r.intensity[0] - 2.0).abs() < 1e-5, "{:?}", r.intensity);
        // A negative range acts as its magnitude, as in raster's 1 / range².
        assert_eq!(r.inverse_range_squared, 1.0 / 16.0);
        // Power in lumens, for choosing lights, gives back Φ.
        assert!((power(&r) - light.intensity).abs() < 1e-3 * light.intensity);
    }

    #[test]
    fn bad_lights_are_refused_with_a_reason() {
        let t = GlobalTransform::from(Transform::from_xyz(0.0, 1.0, 0.0));
        let flat = GlobalTransform::from(Transform::from_scale(Vec3::new(1.0, 1.0, 0.0)));
        let nan = GlobalTransform::from(Transform::from_xyz(f32::NAN, 0.0, 0.0));
        let point = |l: PointLight, t: &GlobalTransform| point_light(&l, t).err();
        assert!(point(default(), &nan).unwrap().contains("transform"));
        assert!(
            point(
                PointLight {
                    range: 0.0,
                    ..default()
                },
                &t
            )
            .unwrap()
            .contains("range 0")
        );
        assert!(
            point(
                PointLight {
                    range: f32::NAN,
                    ..default()
                },
                &t
            )
            .is_some()
        );
        assert!(
            point(
                PointLight {
                    intensity: -1.0,
                    ..default()
                },
                &t
            )
            .unwrap()
            .contains("intensity")
        );
        assert!(
            point(
                PointLight {
                    radius: f32::NAN,
                    ..default()
                },
                &t
            )
            .unwrap()
            .contains("radius")
        );
        assert!(
            point(
                PointLight {
                    color: Color::linear_rgb(f32::NAN, 0.0, 0.0),
                    ..default()
                },
                &t
            )
            .unwrap()
            .contains("colour")
        );
        assert!(
            point(
                PointLight {
                    intensity: 3e38,
                    color: Color::linear_rgb(100.0, 1.0, 1.0),
                    ..default()
                },
                &t
            )
            .is_some()
        );
        // An infinite range never fades.
        let far = point_light(
            &PointLight {
                range: f32::INFINITY,
                ..default()
            },
            &t,
        )
        .unwrap();
        assert_eq!(far.inverse_range_squared, 0.0);
        // A zero-scale transform has no forward axis for a spot or a sun.
        let zero = GlobalTransform::from(Transform::from_scale(Vec3::ZERO));
        assert!(
            spot_light(&default(), &zero)
                .unwrap_err()
                .contains("direction")
        );
        assert!(
            spot_light(
                &SpotLight {
                    outer_angle: f32::NAN,
                    ..default()
                },
                &t
            )
            .is_err()
        );
        assert!(directional_light(&default(), &zero, None).is_err());
        let disc = SunDisc {
            angular_diameter: f32::NAN,
        };
        assert!(
            directional_light(&default(), &t, Some(&disc))
                .unwrap_err()
                .contains("sun disc")
        );
        // A rect light needs a positive size and a transform that keeps it a rectangle.
        assert!(
            rect_light(
                &RectLight {
                    width: 0.0,
                    ..default()
                },
                &t
            )
            .unwrap_err()
            .contains("size")
        );
        assert!(
            rect_light(
                &RectLight {
                    height: f32::NAN,
                    ..default()
                },
                &t
            )
            .is_err()
        );
        let squashed = GlobalTransform::from(Transform::from_scale(Vec3::new(0.0, 1.0, 1.0)));
        assert!(
            rect_light(&default(), &squashed)
                .unwrap_err()
                .contains("flattens")
        );
        // A flat Z scale leaves a rect light whole, since it lies in local XY.
        assert!(rect_light(&default(), &flat).is_ok());
    }
}
