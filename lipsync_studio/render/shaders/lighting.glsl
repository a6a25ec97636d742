// Blinn-Phong with a soft three-point rig fixed to the camera (key upper left, fill right,
// rim behind), a sky/ground ambient, and the mouth-interior occlusion. Evaluated per vertex:
// on llvmpipe per-pixel lighting doubled the frame time, and the heads are dense enough
// (5k-27k vertices) that the difference does not show. Prepended to the vertex shaders.
// The display transform (display_color, display.glsl) runs per vertex too, so the fragment
// shader only writes the interpolated colour: llvmpipe shades every partly covered 4x4 block
// of each small triangle, and a per-pixel pow() cost a fifth of the frame. Interpolating
// display values across a triangle of a few pixels is indistinguishable from linear ones.
// The eyes are the exception: their iris is drawn per pixel (eye.frag).
uniform vec3 u_albedo;          // linear RGB of a material of uniform colour...
uniform float u_uniform_albedo; // ...used when 1; 0 takes the per-vertex albedo (render/shading.py)
uniform float u_specular;
uniform float u_shininess;
uniform float u_wrap;           // wrapped diffuse softens the terminator on skin
uniform float u_exposure;       // < 1 inside the mouth, shaded by the lips

const vec3 KEY_DIR = normalize(vec3(-0.55, 0.55, 0.65));
const vec3 KEY_COLOR = vec3(1.00, 0.96, 0.90) * 1.05;
const vec3 FILL_DIR = normalize(vec3(0.75, 0.05, 0.55));
const vec3 FILL_COLOR = vec3(0.80, 0.87, 1.00) * 0.38;
const vec3 RIM_DIR = normalize(vec3(0.25, 0.60, -0.75));
const vec3 RIM_COLOR = vec3(1.00, 1.00, 1.00) * 0.55;
const vec3 SKY = vec3(0.34, 0.36, 0.40);
const vec3 GROUND = vec3(0.16, 0.14, 0.13);

vec3 one_light(vec3 n, vec3 v, vec3 l, vec3 color, vec3 albedo) {
    float diffuse = max((dot(n, l) + u_wrap) / (1.0 + u_wrap), 0.0);
    vec3 h = normalize(l + v);
    float norm = (u_shininess + 8.0) / 25.13;   // energy-conserving Blinn-Phong, (n+8)/(8 pi)
    float spec = u_specular * norm * pow(max(dot(n, h), 0.0), u_shininess) * step(0.0, dot(n, l));
    return color * (albedo * diffuse + vec3(spec));
}

// Surfaces seen from behind (lashes, the inside of the lips) are lit on the side we see.
vec3 facing_camera(vec3 p, vec3 n) {
    return dot(n, p) > 0.0 ? -n : n;
}

// Linear radiance leaving a surface point at view-space position p with unit normal n,
// for a viewer on the side the normal faces.
vec3 shade(vec3 p, vec3 n, float occlusion, vec3 albedo) {
    vec3 v = normalize(-p);
    vec3 ambient = mix(GROUND, SKY, 0.5 + 0.5 * n.y) * albedo;
    vec3 color = ambient + one_light(n, v, KEY_DIR, KEY_COLOR, albedo)
        + one_light(n, v, FILL_DIR, FILL_COLOR, albedo);
    // The rim only grazes silhouettes: weight it by how edge-on the surface is.
    float edge = 1.0 - max(dot(n, v), 0.0);
    color += edge * edge * one_light(n, v, RIM_DIR, RIM_COLOR, albedo);
    return color * occlusion * u_exposure;
}

// What the fragment shader interpolates. Each program is compiled for one job, with no branch
// on the material: llvmpipe runs both sides of a branch even when a uniform decides it, so one
// shader for skin and eyes cost every skin vertex the eye path and every skin pixel the iris.
// Centroid: with MSAA, a pixel only partly covered by a triangle seen edge-on would otherwise
// take the colour extrapolated to its centre, outside the triangle, and the cheek's outline in
// front of the side of the head showed as a dotted dark line.
centroid out vec3 v_color;

#ifdef EYE_PROGRAM
// The eyes (render/shading.py, MODE_EYE): the linear light that reaches the vertex for a white
// albedo, and in v_eye its (u, v) about the eye's axis and the specular light (albedo-free) in z.
out vec4 v_eye;

void shade_vertex(vec3 p, vec3 n, float occlusion, vec4 vertex_data) {
    vec3 specular = shade(p, n, occlusion, vec3(0.0));
    v_color = shade(p, n, occlusion, vec3(1.0)) - specular;
    v_eye = vec4(vertex_data.xy, specular.g, 0.0);
}
#else
// Every other surface: the display colour, of the material's albedo or the vertex's own.
void shade_vertex(vec3 p, vec3 n, float occlusion, vec4 vertex_data) {
    // mix with a weight of exactly 0 or 1 returns one side unchanged
    vec3 albedo = mix(vertex_data.rgb, u_albedo, u_uniform_albedo);
    v_color = display_color(shade(p, n, occlusion, albedo));
}
#endif
