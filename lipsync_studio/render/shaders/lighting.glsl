// Blinn-Phong with a soft three-point rig fixed to the camera (key upper left, fill right,
// rim behind), a sky/ground ambient, and the mouth-interior occlusion. Evaluated per vertex:
// on llvmpipe per-pixel lighting doubled the frame time, and the heads are dense enough
// (5k-27k vertices) that the difference does not show. Prepended to the vertex shaders.
// The display transform (display_color, display.glsl) runs per vertex too, so the fragment
// shader only writes the interpolated colour: llvmpipe shades every partly covered 4x4 block
// of each small triangle, and a per-pixel pow() cost a fifth of the frame. Interpolating
// display values across a triangle of a few pixels is indistinguishable from linear ones.
// The eyes are the exception: their iris is drawn per pixel (head.frag).
uniform vec3 u_albedo;          // linear RGB, when u_mode is MODE_UNIFORM
uniform int u_mode;             // MODE_UNIFORM, MODE_VERTEX_ALBEDO or MODE_EYE (render/shading.py)
uniform sampler2D u_vertex_data; // per vertex: albedo, or the eye's (u, v) (render/shading.py)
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


// What the fragment shader interpolates: the display colour, or for an eye (MODE_EYE) the
// linear light that reaches it for a white albedo (colour) and, in v_eye, its (u, v) and the
// specular light (albedo-free) in z.
void shade_vertex(vec3 p, vec3 n, float occlusion, out vec3 color, out vec4 eye) {
    eye = vec4(0.0);
    if (u_mode == 0) {
        color = display_color(shade(p, n, occlusion, u_albedo));
        return;
    }
    int width = textureSize(u_vertex_data, 0).x;
    vec4 data = texelFetch(u_vertex_data, ivec2(gl_VertexID % width, gl_VertexID / width), 0);
    if (u_mode == 1) {
        color = display_color(shade(p, n, occlusion, data.rgb));
        return;
    }
    vec3 specular = shade(p, n, occlusion, vec3(0.0));
    color = shade(p, n, occlusion, vec3(1.0)) - specular;
    eye = vec4(data.xy, specular.g, 0.0);
}
