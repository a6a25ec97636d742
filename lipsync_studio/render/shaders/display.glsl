// Linear radiance to display sRGB: a gentle shoulder so highlights do not clip, then gamma.
// Shared by the vertex shaders (per-vertex colour) and the head fragment shader (the eyes).
vec3 display_color(vec3 linear) {
    vec3 color = linear / (1.0 + 0.25 * linear);
    return pow(clamp(color, 0.0, 1.0), vec3(1.0 / 2.2));
}
