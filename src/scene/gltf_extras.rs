//! The crate's own data in glTF files: the sphere radius of point and spot lights and the sun
//! disc of directional lights, which glTF's punctual lights cannot say, kept in each light's
//! `extras` (written by `export`, read back here).

use bevy::gltf::GltfExtras;
use bevy::prelude::*;

/// The key of bevy_path_tracer's own data in a glTF object's `extras`. On a light of
/// `KHR_lights_punctual`: `{"bevy_path_tracer": {"radius": r}}`, the radius in metres of a
/// `PointLight` or `SpotLight` that is a sphere light, or `{"bevy_path_tracer":
/// {"sun_disc_angular_diameter": a}}`, a directional light's [`crate::SunDisc`] in radians
/// (glTF lights are points). Bevy's loader keeps `extras` as `GltfExtras`, and the path
/// tracer puts both back when the file is spawned; `tools/reference` reads the same key.
pub const EXTRAS_KEY: &str = "bevy_path_tracer";

/// Gives glTF lights back the sphere radius and the sun disc that `export` keeps in their
/// `extras` (under [`EXTRAS_KEY`]), which Bevy's loader cannot read: it makes every point light
/// a point, gives a spot light its range as radius, and a directional light no disc. Lights
/// without that key keep what the loader gave them. Runs in `PostUpdate` (added by the scene
/// stage), after the scene spawner, so a spawned file is traced with its radii from its first
/// frame.
pub(crate) fn apply_gltf_light_extras(
    mut commands: Commands,
    mut lights: Query<
        (
            Entity,
            &GltfExtras,
            Option<&mut PointLight>,
            Option<&mut SpotLight>,
            Has<DirectionalLight>,
        ),
        Changed<GltfExtras>,
    >,
) {
    for (entity, extras, point, spot, directional) in &mut lights {
        if directional && let Some(angular_diameter) = extras_sun_disc(&extras.value) {
            commands
                .entity(entity)
                .insert(crate::settings::SunDisc { angular_diameter });
        }
        let Some(radius) = extras_light_radius(&extras.value) else {
            continue;
        };
        if let Some(mut light) = point {
            light.radius = radius;
        }
        if let Some(mut light) = spot {
            light.radius = radius;
        }
    }
}

/// The sun disc's angular diameter in a directional light's glTF `extras`, in radians, if the
/// file says one (finite, in [0, π]).
pub(crate) fn extras_sun_disc(extras: &str) -> Option<f32> {
    let value: serde_json::Value = serde_json::from_str(extras).ok()?;
    let angle = value
        .get(EXTRAS_KEY)?
        .get("sun_disc_angular_diameter")?
        .as_f64()? as f32;
    (angle.is_finite() && (0.0..=std::f32::consts::PI).contains(&angle)).then_some(angle)
}

/// The sphere radius in a light's glTF `extras`, if the file says one (finite, ≥ 0).
pub(crate) fn extras_light_radius(extras: &str) -> Option<f32> {
    let value: serde_json::Value = serde_json::from_str(extras).ok()?;
    let radius = value.get(EXTRAS_KEY)?.get("radius")?.as_f64()? as f32;
    (radius >= 0.0 && radius.is_finite()).then_some(radius)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sun_disc_is_read_from_our_extras_only() {
        assert_eq!(
            extras_sun_disc(r#"{"bevy_path_tracer": {"sun_disc_angular_diameter": 0.0093}}"#),
            Some(0.0093)
        );
        for bad in [
            r#"{"sun_disc_angular_diameter": 0.0093}"#,
            r#"{"bevy_path_tracer": {"sun_disc_angular_diameter": -0.1}}"#,
            r#"{"bevy_path_tracer": {"sun_disc_angular_diameter": 4.0}}"#,
            r#"{"bevy_path_tracer": {"radius": 0.25}}"#,
            "not json",
        ] {
            assert_eq!(extras_sun_disc(bad), None, "{bad}");
        }
    }

    #[test]
    fn light_radius_is_read_from_our_extras_only() {
        assert_eq!(
            extras_light_radius(r#"{"bevy_path_tracer": {"radius": 0.25}}"#),
            Some(0.25)
        );
        assert_eq!(
            extras_light_radius(r#"{"bevy_path_tracer": {"radius": 0}, "other": 1}"#),
            Some(0.0)
        );
        for bad in [
            r#"{"radius": 0.25}"#,
            r#"{"bevy_path_tracer": {"radius": -1}}"#,
            r#"{"bevy_path_tracer": {"radius": "big"}}"#,
            r#"{"bevy_path_tracer": {}}"#,
            "not json",
        ] {
            assert_eq!(extras_light_radius(bad), None, "{bad}");
        }
    }
}
