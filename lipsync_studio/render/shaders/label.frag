#version 330 core
// Text drawn by Pillow, premultiplied alpha.
uniform sampler2D u_text;

in vec2 v_uv;
out vec4 f_color;

void main() {
    f_color = texture(u_text, v_uv);
}
