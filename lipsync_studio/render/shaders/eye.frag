// The eyes (render/shading.py, MODE_EYE), drawn per pixel from each fragment's (u, v) about
// its eye's axis, 1 at the iris's edge: pupil, iris with radial fibres, a dark limbal ring and
// the sclera, each edge smoothed over a pixel, so no triangle edge shows. Lighting comes per
// vertex (lighting.glsl): v_color is the light for a white albedo, v_eye.z the specular.
centroid in vec3 v_color;
in vec4 v_eye;

uniform vec3 u_sclera_color;
uniform vec3 u_iris_color;
uniform vec3 u_pupil_color;
uniform float u_pupil_radius;

out vec4 f_color;

vec3 eye_albedo(vec2 uv) {
    float r = length(uv);
    // Edges soften over a pixel, but never more than a little: a tiny eye's pixel spans half
    // its iris, and derivatives (taken per 2x2 block) would make it depend on the block grid.
    float aa = clamp(fwidth(r), 0.01, 0.12);
    float around = atan(uv.y, uv.x);
    // fibres: a few incommensurate frequencies round the iris, stronger towards the pupil
    float fibres = 0.5 + 0.25 * sin(around * 23.0 + 2.0 * sin(around * 7.0))
        + 0.25 * sin(around * 41.0 + 5.0 * r);
    vec3 iris = u_iris_color * mix(0.7, 1.35, fibres) * mix(1.35, 0.9, smoothstep(0.35, 0.9, r));
    // the limbal ring darkens the iris's rim
    iris *= mix(1.0, 0.35, smoothstep(0.72, 0.98, r));
    vec3 albedo = mix(u_pupil_color, iris, smoothstep(u_pupil_radius - aa, u_pupil_radius + aa, r));
    // the limbus is a little soft; the sclera greys slightly towards the corners
    vec3 sclera = u_sclera_color * mix(1.0, 0.82, smoothstep(1.6, 3.2, r));
    return mix(albedo, sclera, smoothstep(1.0 - aa, 1.04 + aa, r));
}

void main() {
    f_color = vec4(display_color(eye_albedo(v_eye.xy) * v_color + vec3(v_eye.z)), 1.0);
}
