// Exact triangle / axis-aligned box overlap by the separating axis theorem (Akenine-Moller 2001):
// the three box normals, the triangle normal and the nine edge cross products. Closed boxes and
// triangles: touching counts as overlap (the same convention as cvcts_eval.voxel_reference).
bool axis_separates(vec3 axis, vec3 v0, vec3 v1, vec3 v2, vec3 h) {
    float p0 = dot(axis, v0), p1 = dot(axis, v1), p2 = dot(axis, v2);
    float r = dot(h, abs(axis));
    return min(p0, min(p1, p2)) > r || max(p0, max(p1, p2)) < -r;
}

bool triangle_box_overlap(vec3 a, vec3 b, vec3 c, vec3 box_center, vec3 h) {
    vec3 v0 = a - box_center, v1 = b - box_center, v2 = c - box_center;
    // box face normals: the triangle's bounding box against the box
    if (any(greaterThan(min(v0, min(v1, v2)), h)) || any(lessThan(max(v0, max(v1, v2)), -h)))
        return false;
    vec3 e0 = v1 - v0, e1 = v2 - v1, e2 = v0 - v2;
    vec3 n = cross(e0, e1);
    if (axis_separates(n, v0, v1, v2, h)) return false;
    vec3 edges[3] = vec3[3](e0, e1, e2);
    for (int i = 0; i < 3; ++i) {
        if (axis_separates(vec3(0.0, -edges[i].z, edges[i].y), v0, v1, v2, h)) return false;
        if (axis_separates(vec3(edges[i].z, 0.0, -edges[i].x), v0, v1, v2, h)) return false;
        if (axis_separates(vec3(-edges[i].y, edges[i].x, 0.0), v0, v1, v2, h)) return false;
    }
    return true;
}
