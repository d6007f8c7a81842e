<!-- The Cornell box of ../cornell_box.xml (Mitsuba 3's mi.cornell_box(), BSD-3-Clause, see ../LICENSE-mitsuba3.txt)
     written in the forms Mitsuba's documentation scenes use: <default> parameters used as $name, a <path> search
     folder, nested <include>s, serialized, OBJ and PLY meshes, unnamed shapes with nested BSDFs, a twosided
     wrapper, an alias, a tent filter, and the path tracer at Mitsuba's default depth (max_depth -1, unbounded). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="256"/>
    <default name="geometry" value="geometry"/>
    <path value="assets"/>

    <integrator type="path"/>

    <sensor type="perspective">
        <string name="fov_axis" value="smaller"/>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="100.0"/>
        <float name="fov" value="39.3077"/>
        <transform name="to_world">
            <lookat origin="0, 0, 3.90" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="tent"/>
        </film>
    </sensor>

    <include filename="include/materials.xml"/>
    <include filename="include/$geometry.xml"/>
</scene>
