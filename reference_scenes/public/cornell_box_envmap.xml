<!-- cornell_box.xml (Mitsuba 3's mi.cornell_box(), BSD-3-Clause, see LICENSE-mitsuba3.txt) opened up and lit the
     way most public Mitsuba scenes are: by an environment map alone (Mitsuba's logo, textures/mitsuba-logo.png,
     from the same repository and licence). Only the floor and the two boxes are kept; the path tracer is at its
     default depth. -->
<scene version="3.0.0">
    <integrator type="path"/>

    <sensor type="perspective">
        <string name="fov_axis" value="smaller"/>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="100.0"/>
        <float name="focus_distance" value="1000"/>
        <float name="fov" value="39.3077"/>
        <transform name="to_world">
            <lookat origin="0, 0, 3.90" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="256"/>
            <integer name="height" value="256"/>
            <rfilter type="gaussian"/>
            <string name="pixel_format" value="rgb"/>
            <string name="component_format" value="float32"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="white">
        <rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/>
    </bsdf>
    <bsdf type="diffuse" id="red">
        <rgb name="reflectance" value="0.570068, 0.0430135, 0.0443706"/>
    </bsdf>

    <emitter type="envmap" id="sky">
        <string name="filename" value="textures/mitsuba-logo.png"/>
        <float name="scale" value="0.5"/>
    </emitter>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <translate value="0.0, -1.0, 0.0"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="cube" id="small-box">
        <transform name="to_world">
            <scale value="0.3"/>
            <rotate y="1" angle="-17"/>
            <translate value="0.335, -0.7, 0.38"/>
        </transform>
        <ref id="red"/>
    </shape>
    <shape type="cube" id="large-box">
        <transform name="to_world">
            <scale value="0.3, 0.61, 0.3"/>
            <rotate y="1" angle="18.25"/>
            <translate value="-0.33, -0.4, -0.28"/>
        </transform>
        <ref id="white"/>
    </shape>
</scene>
