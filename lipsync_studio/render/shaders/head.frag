#version 330 core
// Lighting is done per vertex (lighting.glsl); here only a gentle shoulder so highlights do
// not clip, and linear to sRGB.
in vec3 v_color;

out vec4 f_color;

void main() {
    vec3 color = v_color / (1.0 + 0.25 * v_color);
    f_color = vec4(pow(clamp(color, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
}
